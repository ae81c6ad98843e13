"""Benchmark of forward kinematics: joint logs (fk_track) and every assembly mode (fk_all).

    python -m bench.fk [--seconds 120] [--baseline-samples 100] [--poses 40] [--old-poses 6]

- fk_track on the IK of SPEC's validation circle on design vp (orientation scale 0.2) sampled
  at 1 kHz, in microseconds a sample, against calling fk once a sample from the pose before
  (the baseline, timed on the log's first samples and scaled), and against its 20 us target;
  then the same on the paper's circle on paper-W3, which crosses the forward singularity.
- fk_all on random reachable poses of paper-W3 and vp, in milliseconds a pose, against the
  scalar search it replaced (tests/fk_reference.py, the baseline: brentq bracket by bracket, Newton
  one candidate at a time) and against its 2 ms target.
- The files of ``fk --joints-file --out`` on the vp log: reading the joints (``read_table``) and
  writing the poses (``write_table``), against the writer it replaced (``repr`` of every number,
  joined in Python) and pandas' ``to_csv``; the target (issue 22) leaves them half of fk_track's time.

Every time is the best of --repeat runs, so that other work on the machine counts little.
"""

from __future__ import annotations

import argparse

import numpy as np

from bench import best_of, record
from tests.fk_reference import reference_fk_all  # the former scalar search, the baseline


def bench_track(name, geom, path, seconds, baseline_samples, repeat, smooth=True):
    from rprs.dynamics import forward_kinematics as fkin
    from rprs.dynamics import kinematics as kin

    mu = path(np.arange(0.0, seconds, 1e-3))[0]
    Q = kin.ik(mu, geom).q
    t_track, track = best_of(lambda: fkin.fk_track(Q, geom), repeat)
    err = float(np.nanmax(np.abs(track.poses - mu)))

    def per_sample():
        pose = None
        for q in Q[:baseline_samples]:
            pose = fkin.fk(q, geom, start=pose).pose

    t_base, _ = best_of(per_sample, repeat)
    us, us_base = t_track / len(Q) * 1e6, t_base / baseline_samples * 1e6
    verdict = (
        f"target 20 us: {'met' if us <= 20 else 'MISSED'}, {20 / us:.1f}x margin"
        if smooth
        else "the 20 us target is for smooth logs; this one is followed sample by sample near s = 0"
    )
    record(
        f"fk_track, {name}",
        f"{us:.2f} us a sample",
        baseline=f"fk a sample: {us_base:.1f} us ({us_base / us:.0f}x)",
        target="<= 20 us" if smooth else "",
        met=us <= 20 if smooth else None,
    )
    print(
        f"  {name:34s} {len(Q):7d} samples {us:8.2f} us/sample  (fk per sample {us_base:8.1f} us: "
        f"{us_base / us:6.1f}x; {verdict})"
    )
    print(
        f"  {'':34s} {t_track:7.2f} s for the log; max |pose - IK pose| {err:.1e}; failed {len(track.failed)}; "
        f"mode changes {len(track.mode_changes)}; full searches {track.full_searches}"
    )


def bench_files(geom, path, seconds, repeat):
    import tempfile
    from pathlib import Path

    import pandas as pd

    from rprs.dynamics import forward_kinematics as fkin
    from rprs.dynamics import kinematics as kin
    from rprs.dynamics.paths import POSE_COLUMNS, read_table, write_table

    mu = path(np.arange(0.0, seconds, 1e-3))[0]
    Q = kin.ik(mu, geom).q
    t_track, track = best_of(lambda: fkin.fk_track(Q, geom), repeat)
    rows = np.c_[track.poses[:, :3], np.degrees(track.poses[:, 3:])]
    with tempfile.TemporaryDirectory() as tmp:
        joints, poses = Path(tmp) / "joints.csv", Path(tmp) / "poses.csv"
        write_table(joints, ("TH1", "TH2", "TH3", "D1", "D2", "D3"), np.c_[np.degrees(Q[:, :3]), Q[:, 3:]])
        t_read, back = best_of(lambda: read_table(joints, ("TH1", "TH2", "TH3", "D1", "D2", "D3")), repeat)
        t_write, _ = best_of(lambda: write_table(poses, POSE_COLUMNS, rows), repeat)
        exact = np.array_equal(read_table(poses, POSE_COLUMNS), rows)

        def by_repr():  # the writer fk --out had before issue 22
            lines = [",".join(POSE_COLUMNS)] + [",".join(repr(float(v)) for v in r) for r in rows]
            poses.write_text("\n".join(lines) + "\n")

        t_repr, _ = best_of(by_repr, max(1, repeat // 3))
        frame = pd.DataFrame(rows, columns=list(POSE_COLUMNS))
        t_pandas, _ = best_of(lambda: frame.to_csv(poses, index=False, float_format="%.17g"), max(1, repeat // 3))
    files = t_read + t_write
    print(
        f"  {len(Q)} samples: read the joints {t_read:.3f} s, write the poses {t_write:.3f} s (exact: {exact}); "
        f"the former writer {t_repr:.3f} s ({t_repr / t_write:.1f}x), pandas to_csv {t_pandas:.3f} s "
        f"({t_pandas / t_write:.1f}x)"
    )
    record(
        f"fk --out: the {len(Q)}-sample log read and its poses written",
        f"{files:.3f} s",
        baseline=f"fk_track: {t_track:.3f} s ({files / t_track:.2f}x)",
        target="<= 0.5x fk_track",
        met=files <= 0.5 * t_track,
    )
    print(
        f"  read + write {files:.3f} s against fk_track {t_track:.3f} s: {files / t_track:.2f} x; "
        f"target <= 0.5 x: {'met' if files <= 0.5 * t_track else 'MISSED'}"
    )


def bench_fk_all(designs, n_poses, n_old, repeat, seed):
    from rprs.dynamics import forward_kinematics as fkin
    from rprs.dynamics import kinematics as kin

    for name, geom in designs:
        rng = np.random.default_rng(seed)
        poses: list[np.ndarray] = []
        while len(poses) < n_poses:  # reachable working-mode poses, tilted up to 0.5 rad
            mu = np.r_[rng.uniform(-0.04, 0.04, 2), rng.uniform(0.1, 0.3), rng.uniform(-0.5, 0.5, 3)]
            if kin.check_pose(mu, geom).reachable:
                poses.append(mu)
        Q = kin.ik(np.array(poses), geom).q
        fkin.fk_all(Q[0], geom)  # first call: lazy imports and caches
        new = [best_of(lambda q=q, g=geom: fkin.fk_all(q, g), repeat) for q in Q]
        old = [best_of(lambda q=q, g=geom: reference_fk_all(q, g), max(1, repeat // 3)) for q in Q[:n_old]]
        same = all(len(s) == len(o[0]) for (_, s), (_, o) in zip(new, old))
        t_new = float(np.median([t for t, _ in new])) * 1e3
        t_old = float(np.median([t for t, _ in old])) * 1e3
        modes = np.mean([len(s) for _, s in new])
        record(
            f"fk_all, every assembly mode, {name}",
            f"{t_new:.2f} ms a pose",
            baseline=f"the scalar search: {t_old:.1f} ms ({t_old / t_new:.0f}x)",
            target="<= 2 ms",
            met=t_new <= 2,
        )
        print(
            f"  {name:10s} {n_poses:3d} poses, {modes:.1f} modes each: {t_new:6.2f} ms/pose (median)  "
            f"(scalar search {t_old:6.1f} ms on {n_old}: {t_old / t_new:5.1f}x; target 2 ms: "
            f"{'met' if t_new <= 2 else 'MISSED'}); same mode count as the scalar search: {same}"
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0, help="length of the 1 kHz joint log, s (default 120)")
    ap.add_argument("--baseline-samples", type=int, default=100, help="samples of the fk-per-sample baseline")
    ap.add_argument("--poses", type=int, default=40, help="random poses a design for fk_all")
    ap.add_argument("--old-poses", type=int, default=6, help="of which the scalar search also solves this many")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each timing; the best counts")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random poses")
    args = ap.parse_args()
    from rprs.dynamics.params import DESIGNS
    from rprs.dynamics.paths import Circle

    print("fk_track: IK of a circle at 1 kHz, then FK of the whole joint log in one call")
    bench_track(
        "vp, circle (orientation x 0.2)",
        DESIGNS["vp"],
        Circle(orientation_scale=0.2),
        args.seconds,
        args.baseline_samples,
        args.repeat,
    )
    bench_track(
        "paper-W3, circle (crosses s = 0)",
        DESIGNS["paper-W3"],
        Circle(),
        min(args.seconds, 10.0),
        args.baseline_samples,
        args.repeat,
        smooth=False,
    )
    print("files of fk --joints-file --out: the vp log read, its poses written")
    bench_files(DESIGNS["vp"], Circle(orientation_scale=0.2), args.seconds, args.repeat)
    print("fk_all: every assembly mode of one joint vector")
    bench_fk_all(
        [(n, DESIGNS[n]) for n in ("paper-W3", "vp")],
        args.poses,
        min(args.old_poses, args.poses),
        args.repeat,
        args.seed,
    )


if __name__ == "__main__":
    main()
