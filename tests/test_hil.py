"""The rig and the controller stack over LCM (stewart_drake/experiments/hil.py,
docs/hardware_in_the_loop.md): the messages as lcm-gen makes them, the pair over ``memq://``
in one process against the direct loop, both watchdogs, and two processes over UDP
multicast inside a private network namespace this test creates (never the host's network).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from stewart_drake.digital.supervisor import fault_code
from stewart_drake.experiments import hil
from stewart_drake.experiments.messages import command_t, status_t
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import load_paper_scenario
from stewart_drake.hardware.faults import FaultConfig
from stewart_drake.mechanism.kinematics import inverse_kinematics

MESSAGES = Path(hil.__file__).parent / "messages"
REPO = Path(__file__).resolve().parents[1]
T = hil.SAMPLE_PERIOD


def four_axis(duration=0.6, **changes):
    scenario = load_paper_scenario("four_axis")
    scenario.duration, scenario.logging.metrics_start = duration, duration / 2
    for name, value in changes.items():
        setattr(scenario, name, value)
    return scenario


def test_the_generated_messages_are_what_lcm_gen_makes_of_the_definitions(tmp_path):
    lcm_gen = shutil.which("lcm-gen") or str(Path(sys.executable).parent / "lcm-gen")
    if not Path(lcm_gen).exists():
        pytest.skip("lcm-gen (from the lcm package) is not on this machine")
    definitions = sorted(MESSAGES.glob("*.lcm"))
    assert [p.name for p in definitions] == ["command_t.lcm", "status_t.lcm"]
    subprocess.run([lcm_gen, "--python", "--ppath", str(tmp_path), *definitions], check=True)
    made = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.py"))
    kept = sorted(p.relative_to(MESSAGES) for p in (MESSAGES / "stewart_lcm").rglob("*.py"))
    assert made == kept
    for name in made:
        assert (tmp_path / name).read_text() == (MESSAGES / name).read_text(), name


def test_a_message_keeps_its_fields_across_the_wire():
    status = status_t()
    status.sequence, status.utime = 17, 51000
    status.lengths = [0.4 + 0.001 * i for i in range(6)]
    status.angular_velocity = [0.1, -0.2, 0.3]
    back = status_t.decode(status.encode())
    assert back.sequence == 17 and list(back.lengths) == status.lengths
    with pytest.raises(ValueError):
        command_t.decode(status.encode())  # the fingerprint tells the types apart


@pytest.mark.parametrize(
    "faults",
    [
        [],
        [
            FaultConfig(kind="bias", start=0.2, legs=[1], magnitude=0.002),
            FaultConfig(kind="force_scale", start=0.3, legs=[3], magnitude=0.5),
        ],
    ],
    ids=["no faults", "encoder and force faults"],
)
def test_over_memq_the_pair_runs_the_direct_loop(faults):
    """Over ``memq://`` in one process each command answers its status before the rig
    integrates the sample, as in the direct loop (``sample_start``): every sampled signal
    (encoders, commands, applied forces, the estimate, the supervisor) equals the direct
    loop's bit for bit, and the plate's pose agrees to 1e-12 m (the direct loop's
    integrator also stops every 30 ms, off the samples by a rounding, for its monitor)."""
    scenario = four_axis(faults=faults)
    reference = run_scenario(four_axis(faults=faults))
    direct = reference.logs
    rig, control = hil.run_in_one_process(scenario)
    for name in ("measured_lengths", "encoder_readings", "applied_force"):
        np.testing.assert_array_equal(rig.logs[name], direct[name], name)
    for name in ("force", "q_hat", "supervisor_status", "reference", "lengths_hat"):
        np.testing.assert_array_equal(control.logs[name], direct[name], name)
    np.testing.assert_allclose(rig.logs["pose"], direct["pose"], rtol=0, atol=1e-12)
    assert np.abs(direct["applied_force"]).max() > 100.0
    assert rig.status == "completed" and control.status == reference.status
    assert control.summary["supervisor"]["faulted"] == bool(faults)


def drive(scenario, *, answer_until=None):
    """The pair over memq, the controller answering the statuses before ``answer_until``
    samples only; returns the rig's run."""
    bus = hil.Bus("memq://")
    rig = hil.RigProcess(scenario, bus, realtime_rate=0.0)
    control = hil.ControllerProcess(scenario, bus)
    rig.publish_status()
    while True:
        bus.handle_ready(0.0)
        if answer_until is None or rig.k < answer_until:
            control.handle_pending()
        else:
            control._pending.clear()  # the controller is gone
        bus.handle_ready(0.0)
        rig.take_command()
        if rig.finished():
            break
        rig.next_sample()
    return rig.result("completed", "", 0.0)


def test_the_rig_removes_the_forces_when_the_commands_stop():
    """The controller answers up to sample 100 and no more: the drives keep its last
    force for ``command_watchdog_samples`` samples, then the forces are zero to the end,
    the statuses say so, and the run is ``faulted`` naming the watchdog."""
    scenario = four_axis(0.6)
    n = scenario.hil.command_watchdog_samples
    rig = drive(scenario, answer_until=100)
    summary = rig.summary["hil"]
    last = summary["last_command_applied_at_s"]
    tripped = summary["command_watchdog_tripped_at_s"]
    assert last == pytest.approx(99 * T)
    assert tripped == pytest.approx(last + (n + 1) * T)
    t, applied = rig.logs["time"], rig.logs["applied_force"]
    assert np.all(applied[t >= tripped - 1e-9] == 0.0)
    assert np.all(np.abs(applied[(t > last) & (t < tripped - 1e-9)]) > 1.0)  # held meanwhile
    assert rig.status == "faulted" and "command watchdog" in rig.message
    assert summary["forces_enabled_at_end"] is False


def feed_statuses(bus, scenario, count, start=0):
    lengths = inverse_kinematics(scenario.geometry, scenario.geometry.home_pose)
    for k in range(start, start + count):
        status = status_t()
        status.sequence, status.utime = k, int(round(k * T * 1e6))
        status.lengths = list(lengths)
        status.forces_enabled = 1
        status.publish_ns = time.monotonic_ns()
        bus.publish(scenario.hil.status_channel, status)


def test_the_controller_starts_the_controlled_stop_when_the_status_goes_stale():
    """Ten statuses, then silence: after ``status_watchdog_samples`` sample periods the
    supervisor is in HOLD with the fault ``status_stale``; after ``stale_exit_time`` more
    the run ends ``faulted``. A status that comes back gets the stop's force."""
    scenario = four_axis(2.0)
    scenario.hil.stale_exit_time = 0.05
    bus = hil.Bus("memq://")
    control = hil.ControllerProcess(scenario, bus)
    commands = []
    bus.subscribe(scenario.hil.command_channel, lambda data: commands.append(data))
    feed_statuses(bus, scenario, 10)
    started = time.monotonic()
    result = control.run()
    waited = time.monotonic() - started
    assert control.answered == 9
    assert result.status == "faulted" and "status stream stale" in result.message
    now = result.summary["supervisor"]["now"]
    assert now["state"] == "hold" and now["fault"] == "status_stale"
    assert waited >= scenario.hil.status_watchdog_time + scenario.hil.stale_exit_time
    feed_statuses(bus, scenario, 1, start=10)
    bus.handle_ready(0.0)
    control.handle_pending()
    bus.handle_ready(0.0)
    answer = command_t.decode(commands[-1])
    assert answer.status_sequence == 10
    assert (answer.supervisor_state, answer.fault_code) == (1, fault_code("status_stale"))


def test_memq_is_refused_for_two_processes(capsys):
    from stewart_drake import cli

    assert cli.main(["rig", "four_axis", "--lcm", "memq://"]) == 2
    assert "memq:// reaches only its own process" in capsys.readouterr().err


# --------------------------------------------------------------------------------------
# Two processes over UDP multicast in a private network namespace (unshare -rn): the
# namespace has only its own loopback, with multicast and a 224.0.0.0/4 route on it.
# --------------------------------------------------------------------------------------
NAMESPACE_SETUP = (
    "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
)


def private_network_available() -> bool:
    if not shutil.which("unshare") or not shutil.which("ip"):
        return False
    done = subprocess.run(
        ["unshare", "-rn", "sh", "-c", NAMESPACE_SETUP], capture_output=True, timeout=30
    )
    return done.returncode == 0


def realtime_scheduling() -> list[str]:
    """``chrt -f 20`` where this user may schedule processes first-in-first-out (root, or
    CAP_SYS_NICE), as a rig's computer would run the pair; else nothing. The pair sleeps
    in ``select`` between samples, so the other tests still get the cores."""
    allowed = shutil.which("chrt") and subprocess.run(["chrt", "-f", "20", "true"]).returncode == 0
    return ["chrt", "-f", "20"] if allowed else []


def run_in_private_network(script: str, tmp_path: Path, timeout: float = 180) -> str:
    if not private_network_available():
        if os.environ.get("CI") == "true":
            pytest.fail("unshare -rn and iproute2 are required under CI=true")
        pytest.skip("no private network namespace here (unshare -rn, iproute2)")
    path = tmp_path / "two_processes.sh"
    path.write_text(f"set -u\n{NAMESPACE_SETUP}\ncd {tmp_path}\n{textwrap.dedent(script)}")
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    done = subprocess.run(
        [*realtime_scheduling(), "unshare", "-rn", "bash", str(path)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    return done.stdout + done.stderr


COMMAND = f"{sys.executable} -m stewart_drake"


@pytest.mark.slow
def test_two_processes_run_the_four_axis_command_at_real_time_within_the_papers_bounds(
    tmp_path,
):
    """5 s at real time over UDP multicast: the controller's summary (its estimate
    against the command, what a real controller measures) is within the paper's bounds
    for RNTC, 0.4 mm and 0.3 deg (Sec. 4, Figs. 11-13), the plate's true pose too, and the
    rig reports the command latency and the period's jitter.

    The bounds hold only where the host ran the pair in real time: no command late and no
    overrun. The test machine is shared (a container whose CPU quota throttles every
    process in it, first-in-first-out ones too, when the other tests fill it), so the
    rig's watchdog gets 0.3 s instead of 15 ms here (the kill test holds the default), and
    where the host fell behind the test checks that each process's exit code and status
    say what happened, then skips naming the lateness it measured."""
    out = run_in_private_network(
        f"""
        {COMMAND} rig four_axis --set hil.command_watchdog_samples=100 --out rig \
            > rig.log 2>&1 & RIG=$!
        {COMMAND} control four_axis --out control > control.log 2>&1 & CONTROL=$!
        wait $RIG; echo "rig exit $?"
        wait $CONTROL; echo "control exit $?"
        """,
        tmp_path,
    )
    said = out + (tmp_path / "rig.log").read_text() + (tmp_path / "control.log").read_text()
    rig = json.loads((tmp_path / "rig" / "summary.json").read_text())
    control = json.loads((tmp_path / "control" / "summary.json").read_text())
    timing = rig["hil"]
    assert timing["command_latency_ms"]["count"] >= 1600, said
    assert 2.5 < timing["period_ms"]["p50"] < 3.5, said
    assert rig["simulated_time_s"] == pytest.approx(5.0, abs=0.004), said
    exit_of = {"completed": 0, "faulted": 1}
    assert f"rig exit {exit_of.get(rig['status'], 1)}" in out, said
    assert f"control exit {exit_of.get(control['status'], 1)}" in out, said
    if timing["late_commands"] or timing["overruns"]:
        # a stop says which of the supervisor's detectors saw the lateness (late commands
        # reach the plate late: a cylinder not following, a stale status stream)
        assert control["status"] == "completed" or "supervisor:" in control["message"], said
        pytest.skip(
            f"the host did not run the pair in real time: {timing['late_commands']} late "
            f"commands, {timing['overruns']} overruns, period jitter max "
            f"{timing['period_jitter_ms']['max']:.1f} ms (the bounds need neither)"
        )
    assert "rig exit 0" in out and "control exit 0" in out, said
    assert control["status"] == "completed" and control["controller"] == "RNTC"
    assert control["max_translation_mm"] < 0.4 and control["max_rotation_deg"] < 0.3
    assert rig["max_translation_mm"] < 0.4 and rig["max_rotation_deg"] < 0.3


@pytest.mark.slow
def test_killing_either_process_stops_the_other_safely(tmp_path):
    """The controller killed 1.5 s in: the rig's watchdog removes the forces within
    ``command_watchdog_samples`` + 1 samples of the last command. The rig killed 1.5 s in:
    the controller calls the status stale, starts the controlled stop and ends faulted."""
    out = run_in_private_network(
        f"""
        {COMMAND} rig four_axis --out rig1 > rig1.log 2>&1 & RIG=$!
        {COMMAND} control four_axis --out control1 > control1.log 2>&1 & CONTROL=$!
        until grep -q "waiting for the rig" control1.log 2>/dev/null; do sleep 0.1; done
        sleep 4; kill -9 $CONTROL
        wait $RIG; echo "rig exit $?"
        {COMMAND} rig four_axis --out rig2 > rig2.log 2>&1 & RIG=$!
        {COMMAND} control four_axis --set hil.stale_exit_time=0.2 --out control2 \
            > control2.log 2>&1 & CONTROL=$!
        until grep -q "waiting for the rig" control2.log 2>/dev/null; do sleep 0.1; done
        sleep 4; kill -9 $RIG
        wait $CONTROL; echo "control exit $?"
        """,
        tmp_path,
    )
    assert "rig exit 1" in out and "control exit 1" in out, out
    rig = json.loads((tmp_path / "rig1" / "summary.json").read_text())
    timing = rig["hil"]
    assert rig["status"] == "faulted" and "command watchdog" in rig["message"]
    window = timing["command_watchdog_tripped_at_s"] - timing["last_command_applied_at_s"]
    n = load_paper_scenario("four_axis").hil.command_watchdog_samples
    assert window <= (n + 1) * T + 1e-9
    logs = np.load(tmp_path / "rig1" / "logs.npz")
    after = logs["time"] >= timing["command_watchdog_tripped_at_s"] - 1e-9
    assert after.any() and np.all(logs["applied_force"][after] == 0.0)
    control = json.loads((tmp_path / "control2" / "summary.json").read_text())
    assert control["status"] == "faulted" and "status stream stale" in control["message"]
    assert control["supervisor"]["now"]["fault"] == "status_stale"
