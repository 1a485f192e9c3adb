"""Benchmark: a fit of 3 parameters to a 30 s record at 100 Hz must finish in at most 5 s (issue 16).

The record is a TUS1 free oscillation (models/rigs/tus1_open_u.yaml) generated in memory by the event-driven
simulator (exact stick-slip), with white lidar noise of 0.3 mm and 1 ms sample-time jitter; the fitted
parameters are the dry and viscous friction of the column and its release height.  Generating the record is
not timed; the timed call is ``flpee_opt.calibration.fit`` (building the NLP, initialisation, IPOPT, the
exact-model refinement and the statistics).

    python benchmarks/calibration_speed.py [--repeat N]

Prints the wall time of each run, the ratio to the 5 s target, and the estimates against the truth; the exit
code is 1 if the best run exceeds the target.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flpee_opt.calibration import (
    ChannelFit,
    FreeParameter,
    RecordFit,
    SyntheticChannel,
    SyntheticSpec,
    fit,
    synthetic_record,
)

TARGET_S = 5.0
ENGINE = ROOT / "models" / "rigs" / "tus1_open_u.yaml"
TRUTH = {"columns.main.friction.dry_force": 0.02, "columns.main.friction.viscous_coefficient": 0.1,
         "columns.main.initial.displacement": -0.0786}


def _cpu() -> float:
    """CPU time of this process (s): on a shared machine a steadier figure than the wall time."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    spec = SyntheticSpec(str(ENGINE), [SyntheticChannel("lidar", {"branch": "left"}, "length", "mm", 0.3)],
                         truth={"columns.main.initial.displacement": "-78.6 mm"},
                         set={"columns.main.initial.displacement": "-80 mm"}, t_end=30.0, rate=100.0, jitter=1e-3,
                         seed=2024, name="bench")
    record = synthetic_record(spec)
    print(f"record: {len(record.t)} samples over {record.duration:.2f} s ({1 / record.sample_period:.0f} Hz)")
    params = [FreeParameter("columns.main.friction.dry_force", 0.05, 0.0, 1.0),
              FreeParameter("columns.main.friction.viscous_coefficient", 0.3, 0.0, 5.0),
              FreeParameter("columns.main.initial.displacement", -0.08, -0.2, 0.0)]
    times = []
    for k in range(args.repeat):
        t0, c0 = time.perf_counter(), _cpu()
        result = fit(ENGINE, [RecordFit(record)], [ChannelFit("lidar")], params)
        times.append(time.perf_counter() - t0)
        s = result.solver
        print(f"run {k + 1}: {times[-1]:.2f} s, CPU {_cpu() - c0:.2f} s  (ratio to the {TARGET_S:g} s target: "
              f"{times[-1] / TARGET_S:.2f}; "
              f"IPOPT {s['status']}, {s['iterations']} iterations in {s['wall_time_s']:.2f} s, "
              f"{len(result.information['exact_refinement']['iterations'])} exact-model steps)")
    for path, truth in TRUTH.items():
        e = result.parameters[path]
        print(f"  {path}: {e['estimate']:.6g} +- {e['std_error']:.2g} (truth {truth:g}, "
              f"{(e['estimate'] - truth) / e['std_error']:+.2f} standard errors)")
    best = min(times)
    print(f"best: {best:.2f} s = {best / TARGET_S:.2f} x the {TARGET_S:g} s target -> "
          f"{'PASS' if best <= TARGET_S else 'FAIL'}")
    return 0 if best <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
