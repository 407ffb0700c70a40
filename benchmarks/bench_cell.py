"""Sorting-cell speed: wall seconds per trial by stage, and the Python LeafSystems' overhead.

For each seed: one oracle trial (build, settle, perceive, plan, execute wall seconds and the
execute phase's real-time factor = simulated s / wall s). Then the same scene is rebuilt with the arm
driven by a C++ TrajectorySource replaying the trial's desired joint path and no Python LeafSystem
(no segmenter/grasp selector, suction or planner), settled the same way and simulated for the same
simulated time: its real-time factor over the full diagram's is the replay ratio. Without suction
the replay lifts nothing, so its contact load is lighter (no held object on the lip's contact
spheres) and the replay ratio overstates what the Python systems cost. The benchmark therefore also
times every call the simulator makes into the Python systems (the planner's update and outputs, the
suction's outputs; nested calls counted once; the perception and planning of the observation
excluded, they are their own stages) during the same trial: the slowdown that time causes,
execute / (execute - Python time), is the Python-systems slowdown of the trial's own motion.
SceneGraph's pose update of each step is shared by every geometry query of that step, the plant's
contact query included; the suction system's first pose lookup of a step would trigger it, so the
timer computes it just before the timed call (an idempotent cache evaluation that changes nothing in
the simulation) and the C++ work is not counted as Python time.

With ``--segmenter CKPT`` the benchmark also times the perception stage of that segmenter on every
seed's settled frame (segmenter + workspace gate + regions + grasp, ``bench_perception.measure_scene``,
median over seeds beside the 60 ms target) and reports the picks per minute of simulated time of
the oracle trials it ran (``drake_systems.trials.metrics.throughput``).

    .venv/bin/python benchmarks/bench_cell.py [--seeds 0 2 3] [--segmenter models/segmenters/no_aug.pt]
        [--threads 2] [--out bench_cell.json]

Numbers depend on machine load (other processes share the cores); compare within one run.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

STAGES = ("build", "settle", "perceive", "plan", "execute", "total")
TARGET_SLOWDOWN = 1.25  # the Python systems may slow the simulation by at most this factor


class PythonSystemTimer:
    """Wall seconds spent inside the Python LeafSystems' callbacks (outermost calls only)."""

    def __init__(self):
        self.seconds, self._depth, self._patched = 0.0, 0, []
        self.execute_seconds = 0.0  # of which during SortingTrial.execute (the attempt's motion)

    def __enter__(self):
        from drake_systems.cell import SortingTrial
        from drake_systems.planner import PickPlacePlanner
        from drake_systems.suction import SuctionSystem

        execute = SortingTrial.execute

        def timed_execute(trial, *args, **kwargs):
            before = self.seconds
            try:
                return execute(trial, *args, **kwargs)
            finally:
                self.execute_seconds += self.seconds - before

        self._patched.append((SortingTrial, "execute", execute))
        SortingTrial.execute = timed_execute

        for cls, names in ((PickPlacePlanner, ("_update", "_calc_desired", "_calc_command", "_calc_status")),
                           (SuctionSystem, ("_calc_forces", "_calc_quality", "_calc_attached", "_calc_gap",
                                            "_calc_contact"))):
            for name in names:
                original = getattr(cls, name)
                self._patched.append((cls, name, original))
                setattr(cls, name, self._timed(original))
        return self

    def _timed(self, function):
        from drake_systems.suction import SuctionSystem

        def timed(*args, **kwargs):
            if self._depth == 0 and isinstance(args[0], SuctionSystem):
                # SceneGraph's pose update of this plant step (the kinematics every geometry query of the
                # step shares, the plant's own contact query included) is computed here, untimed: it is
                # C++ work the step does anyway, and would otherwise count for whichever system asks first
                system, context = args[0], args[1]
                system.get_query_input_port().Eval(context).GetPoseInWorld(system._cup_frame_id)
            self._depth += 1
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self._depth -= 1
                if self._depth == 0:
                    self.seconds += time.perf_counter() - start
        return timed

    def __exit__(self, *exc):
        for cls, name, original in self._patched:
            setattr(cls, name, original)
        return False


def replay_rtf(cell, seed: int, contaminant_class: int, trace_t: np.ndarray, trace_q: np.ndarray) -> dict:
    """Real-time factor of the C++-only diagram over the trial's motion (arm parked while settling)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.trajectories import PiecewisePolynomial

    spec = cell.sample_spec(seed, contaminant_class)
    home = np.asarray(cell.config.planner.home_q)
    t0 = spec.settle.max_time  # the scene has settled (or run out of settle time) by then
    times = np.concatenate([[0.0, t0], trace_t - trace_t[0] + t0 + cell.config.check_interval])
    path = np.vstack([home[None], home[None], trace_q])
    cell.build(spec, replay_q=PiecewisePolynomial.FirstOrderHold(times, path.T))
    simulator = Simulator(cell.diagram)
    context = simulator.get_mutable_context()
    cell.plant.SetPositions(cell.plant.GetMyMutableContextFromRoot(context), cell.ur5.model, home)
    simulator.Initialize()
    simulator.AdvanceTo(t0)
    start = time.perf_counter()
    simulator.AdvanceTo(times[-1])
    wall = time.perf_counter() - start
    return {"sim_time": float(times[-1] - t0), "wall": wall, "rtf": float((times[-1] - t0) / wall)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 2, 3])
    parser.add_argument("--class", dest="cls", type=int, default=3, help="contaminant class of every trial")
    parser.add_argument("--segmenter", type=Path, default=None,
                        help="also time this checkpoint's perception stage on every seed's frame")
    parser.add_argument("--threads", type=int, default=2, help="torch threads of the perception stage")
    parser.add_argument("--out", type=Path, default=Path("bench_cell.json"))
    args = parser.parse_args()

    import torch
    from bench_perception import TARGET_MS, measure_scene

    from drake_systems import SortingCellConfig, build_sorting_cell
    from drake_systems.trials.metrics import throughput
    from wastegan.atomic import write_json

    torch.set_num_threads(args.threads)

    config = SortingCellConfig.preset("lab")
    config.check_interval = 0.02  # finer trace of the desired path for the replay
    cell = build_sorting_cell(config, segmenter="oracle")
    rows, records = [], []
    for seed in args.seeds:
        with PythonSystemTimer() as timer:
            record, artifacts = cell.run_trial(seed, contaminant_class=args.cls, keep_images=True)
        records.append({**record.to_dict(), "status": "ok"})
        t = record.timings
        # the observation's perception + planning run inside the planner's update: their own stages
        python_s = max(timer.execute_seconds - t["perceive"] - t["plan"], 0.0)
        full_rtf = t["sim_time"] / max(t["execute"] + t["perceive"] + t["plan"], 1e-9)
        replay = replay_rtf(cell, seed, args.cls, artifacts.trace_t, artifacts.trace_q)
        slowdown = t["execute"] / max(t["execute"] - python_s, 1e-9)
        rows.append({"seed": seed, "success": record.grasp_success, "failure_reason": record.failure_reason,
                     **{k: t[k] for k in STAGES}, "sim_time": t["sim_time"], "rtf_full": full_rtf,
                     "rtf_cpp_only": replay["rtf"], "replay_ratio": replay["rtf"] / full_rtf,
                     "python_s": python_s, "python_slowdown": slowdown})
        print(f"seed {seed}: success={record.grasp_success} " + " ".join(f"{k}={t[k]:.2f}s" for k in STAGES)
              + f" rtf_full={full_rtf:.2f} rtf_cpp_only={replay['rtf']:.2f} python={python_s:.2f}s "
              f"slowdown={slowdown:.2f}x", flush=True)
    median = {k: statistics.median(r[k] for r in rows) for k in (*STAGES, "rtf_full", "rtf_cpp_only",
                                                                   "replay_ratio", "python_s", "python_slowdown")}
    flow = throughput(records)
    perception = [measure_scene(config, args.segmenter, seed, runs=10) for seed in args.seeds] if args.segmenter else []
    summary = {"rows": rows, "median": median, "seeds": args.seeds, "class": args.cls, "throughput": flow,
               "perception": perception,
               "perception_median_ms": statistics.median(r["stage_ms"] for r in perception) if perception else None,
               "note": "wall-clock numbers depend on machine load; the ratio compares diagrams within this run"}
    write_json(args.out, summary)
    print("\n| stage | median wall s |\n|---|---|")
    for k in STAGES:
        print(f"| {k} | {median[k]:.2f} |")
    print(f"\nexecute real-time factor: full diagram {median['rtf_full']:.2f}x, "
          f"C++-only replay (nothing held) {median['rtf_cpp_only']:.2f}x: replay ratio {median['replay_ratio']:.2f}x")
    verdict = "within" if median["python_slowdown"] <= TARGET_SLOWDOWN else "above"
    print(f"Python LeafSystems slow the trial's simulation by {median['python_slowdown']:.2f}x (median; time inside "
          f"their callbacks {median['python_s']:.2f} s of {median['execute']:.2f} s execute), {verdict} the "
          f"{TARGET_SLOWDOWN}x target")
    ppm = flow["picks_per_minute"]
    print(f"oracle trials: {'n/a' if ppm is None else f'{ppm:.1f}'} picks per minute of simulated time "
          f"({flow['n_cycles']} picks, median cycle {flow['median_cycle_s'] or float('nan'):.2f} s)")
    for r in perception:
        print(f"perception seed {r['seed']}: stage {r['stage_ms']:.1f} ms (segmenter {r['predict_ms']:.1f}, "
              f"gate + regions + grasp {r['select_ms']:.1f}, gate alone {r['gate_ms']:.1f}); picked={r['picked']}")
    if perception:
        print(f"perception stage per frame, median over seeds: {summary['perception_median_ms']:.1f} ms on "
              f"{args.threads} threads (target <= {TARGET_MS:.0f} ms)")
    print(f"numbers depend on machine load; wrote {args.out}")


if __name__ == "__main__":
    main()
