"""Wall time of ``stewart-drake freqresp``: one axis's estimate per controller, all six axes
under the four controllers on a 2-worker LocalCluster, and the parallel efficiency.

    python benchmarks/freqresp_benchmark.py --json [--axis z] [--short]

One axis's estimate is its two runs (the reference and the plate wrench, each the whole
closed loop for the plan's duration) and their spectra, one after the other in this
process, the scenario planned and checked first (``plan_s``, reported apart). All axes x
controllers are the 48 runs on a LocalCluster of 2 single-threaded worker processes,
started and warmed by one run per worker before the clock starts
(``cluster_startup_s`` apart). ``parallel_efficiency`` = the serial time (six times the
sum over the controllers of one axis's estimate) / (2 x the cluster's wall time);
``dispatch_efficiency`` = the runs' own wall times in the workers, summed / (2 x the
cluster's wall time): what the runner loses besides the two workers slowing each other
down on a 2-core machine. ``--short`` uses a plan of 4.2 s runs instead of the default
16 s (a quick look; the default plan is the command's).
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stewart_drake.analysis.frequency_response_runs import (  # noqa: E402
    ExcitationPlan,
    measure,
    plan_tasks,
    run_task,
)
from stewart_drake.digital.gains import PAPER_CONTROLLERS  # noqa: E402
from stewart_drake.experiments.batch import dask_client  # noqa: E402
from stewart_drake.experiments.scenarios import load_paper_scenario  # noqa: E402
from stewart_drake.mechanism.geometry import AXES  # noqa: E402

SHORT = ExcitationPlan(
    band=(0.6, 150.0), lines=20, period=1.5, periods=1, realizations=2, settle=0.3, taper=0.3
)
WORKERS = 2


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--axis", default="z", choices=AXES, help="the axis timed alone (z)")
    parser.add_argument("--short", action="store_true", help="4.2 s runs instead of 16 s")
    args = parser.parse_args(argv)
    plan = SHORT if args.short else ExcitationPlan()
    scenario = load_paper_scenario("four_axis")

    start = time.perf_counter()
    tasks = plan_tasks(scenario, plan)
    plan_s = time.perf_counter() - start
    run_task(next(t for t in tasks if t.kind == "reference"))  # pydrake, the kernels: warm

    one_axis = {}
    for controller in PAPER_CONTROLLERS:
        mine = [t for t in tasks if t.axis == args.axis and t.controller == controller]
        start = time.perf_counter()
        results = measure(mine, in_process=True)
        one_axis[controller] = time.perf_counter() - start
        assert all(r.status == "completed" for r in results), [r.message for r in results]

    start = time.perf_counter()
    with dask_client(workers=WORKERS) as client:
        client.wait_for_workers(WORKERS)
        warm = next(t for t in tasks if t.kind == "reference")
        client.gather(
            [
                client.submit(run_task, warm, pure=False, workers=[w])
                for w in client.scheduler_info()["workers"]
            ]
        )
        startup = time.perf_counter() - start
        start = time.perf_counter()
        results = measure(tasks, client=client)
        parallel = time.perf_counter() - start
    statuses = sorted({r.status for r in results})
    serial = len(AXES) * sum(one_axis.values())
    out = {
        "plan_s": plan_s,
        "one_axis_s": one_axis,
        "one_axis": args.axis,
        "all_axes_x_controllers_s": parallel,
        "runs": len(results),
        "statuses": statuses,
        "workers": WORKERS,
        "serial_estimate_s": serial,
        "parallel_efficiency": serial / (WORKERS * parallel),
        "dispatch_efficiency": sum(r.wall_time_s for r in results) / (WORKERS * parallel),
        "mean_run_in_worker_s": sum(r.wall_time_s for r in results) / len(results),
        "simulated_s_per_run": plan.duration,
        "cluster_startup_s": startup,
        "cpus": os.cpu_count(),
        "plan": "short" if args.short else "default",
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for key, value in out.items():
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
