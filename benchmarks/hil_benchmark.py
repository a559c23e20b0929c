"""Speed of the hardware-in-the-loop pair (docs/hardware_in_the_loop.md).

``python benchmarks/hil_benchmark.py [--json] [--duration 3] [--no-processes]``

1. The rig and the controller stack over ``memq://`` in this process, unpaced
   (``hil.run_in_one_process``'s loop): the CPU time of each one's work per 3 ms sample
   (the rig: integrate the sample, take the encoders, publish, take the command; the
   controller: advance the stack, answer), mean and p99 in ms, and the headroom against
   real time (3 ms / the mean: how many times faster than real time each could run alone).
2. Unless ``--no-processes``: ``stewart-drake rig`` and ``stewart-drake control`` as two
   processes over UDP multicast inside a private network namespace (``unshare -rn``;
   skipped where there is none), 5 s of the four-axis command at real time: the command
   latency and the 3 ms period's jitter (p50, p99, max, ms), late commands, overruns and the
   achieved real-time rate, from the two summaries.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from stewart_drake.experiments import hil
from stewart_drake.experiments.scenarios import load_paper_scenario

REPO = Path(__file__).resolve().parents[1]
NAMESPACE_SETUP = (
    "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
)


def in_process(duration: float) -> dict:
    scenario = load_paper_scenario("four_axis")
    scenario.duration, scenario.logging.metrics_start = duration, duration / 2
    bus = hil.Bus("memq://")
    rig = hil.RigProcess(scenario, bus, realtime_rate=0.0)
    control = hil.ControllerProcess(scenario, bus)
    rig_cpu, control_cpu = [], []
    rig.publish_status()
    while True:
        bus.handle_ready(0.0)
        start = time.process_time()
        control.handle_pending()
        control_cpu.append(time.process_time() - start)
        start = time.process_time()
        bus.handle_ready(0.0)
        rig.take_command()
        if rig.finished():
            break
        rig.next_sample()
        rig_cpu.append(time.process_time() - start)
    out = {}
    for name, cpu in (("rig", rig_cpu[10:]), ("controller", control_cpu[10:])):
        cpu = np.asarray(cpu)
        out[f"{name}_cpu_per_sample_ms"] = float(cpu.mean() * 1e3)
        out[f"{name}_cpu_per_sample_p99_ms"] = float(np.percentile(cpu, 99) * 1e3)
        out[f"{name}_headroom"] = float(hil.SAMPLE_PERIOD / cpu.mean())
    return out


def two_processes() -> dict:
    if not shutil.which("unshare"):
        return {"two_processes": "skipped: no unshare"}
    folder = Path(tempfile.mkdtemp(prefix="hil_benchmark_"))
    command = f"{sys.executable} -m stewart_drake"
    script = f"""
{NAMESPACE_SETUP}
cd {folder}
{command} rig four_axis --out rig > rig.log 2>&1 & RIG=$!
{command} control four_axis --out control > control.log 2>&1 & CONTROL=$!
wait $RIG; wait $CONTROL
"""
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    done = subprocess.run(
        ["unshare", "-rn", "bash", "-c", script], capture_output=True, text=True, env=env
    )
    try:
        rig = json.loads((folder / "rig" / "summary.json").read_text())
        control = json.loads((folder / "control" / "summary.json").read_text())
    except FileNotFoundError:
        return {"two_processes": f"failed: {done.stderr[-500:]}"}
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    timing = rig["hil"]
    out = {"rig_status": rig["status"], "controller_status": control["status"]}
    for name in ("command_latency_ms", "period_jitter_ms"):
        for stat in ("p50", "p99", "max"):
            out[f"{name.removesuffix('_ms')}_{stat}_ms"] = timing[name].get(stat)
    out.update(
        late_commands=timing["late_commands"],
        overruns=timing["overruns"],
        achieved_realtime_rate=rig["realtime"]["achieved_rate"],
        rig_cpu_per_sample_p50_ms=timing["cpu_per_sample_ms"].get("p50"),
        controller_cpu_per_sample_p50_ms=control["hil"]["cpu_per_sample_ms"].get("p50"),
        controller_max_translation_mm=control.get("max_translation_mm"),
        controller_max_rotation_deg=control.get("max_rotation_deg"),
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--duration", type=float, default=3.0, help="in-process run (s)")
    parser.add_argument("--no-processes", action="store_true", help="skip the two processes")
    args = parser.parse_args()
    results = in_process(args.duration)
    if not args.no_processes:
        results.update(two_processes())
    if args.json:
        print(json.dumps(results))
    else:
        for name, value in results.items():
            print(f"{name} {value}")


if __name__ == "__main__":
    main()
