"""A picture of the robot: the 3-RPRS following a path, rendered to a GIF.

    python -m studies.animation [--out results] [--quick] [--path polygon|circle]

The closed-loop run (the CasADi plant, PC, design vp) is replayed in MuJoCo's offscreen
renderer (MUJOCO_GL=egl, or osmesa with Debian's libosmesa6), each frame assembled
from the pose by our IK. Without GL it falls back to a matplotlib 3-D stick figure.
Writes animation.gif and animation_frame.png.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from control.paths import path as make_path
from control.simulate import Disturbances, simulate
from dynamics import kinematics as kin
from dynamics.params import DESIGNS

from ._io import run_study, save_figure

os.environ.setdefault("MUJOCO_GL", "egl")


def _mujoco_frames(geom, poses, size=(480, 640)):
    import mujoco

    from control import mujoco_plant as mp

    model, data = mp.load(geom)
    renderer = mujoco.Renderer(model, *size)
    frames = []
    for mu in poses:
        mp.set_pose(model, data, geom, mu)
        renderer.update_scene(data, camera="view")
        frames.append(renderer.render().copy())
    return frames


def _stick_frames(geom, poses):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = []
    for mu in poses:
        fig = plt.figure(figsize=(6.4, 4.8))
        ax = fig.add_subplot(projection="3d")
        C = kin.ik_points(mu, geom)
        sol = kin.ik(mu, geom)
        t = np.linspace(0, 2 * np.pi, 100)
        ax.plot(geom.d_max * np.cos(t), geom.d_max * np.sin(t), 0 * t, color="0.6")
        for i in range(3):
            B = sol.d[i] * np.array([np.cos(sol.theta[i]), np.sin(sol.theta[i]), 0])
            ax.plot(*np.stack([np.zeros(3), B]).T, color="0.4", lw=2)
            ax.plot(*np.stack([B + [0, 0, geom.delta], C[i]]).T, color="tab:blue", lw=3)
        tri = np.vstack([C, C[:1]])
        ax.plot(*tri.T, color="goldenrod", lw=3)
        ax.set_xlim(-0.9, 0.9)
        ax.set_ylim(-0.9, 0.9)
        ax.set_zlim(0, 0.6)
        ax.set_box_aspect((1.8, 1.8, 0.6))
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    return frames


def main(out_dir="results", budget="full", path_name="polygon") -> list[Path]:
    from PIL import Image

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    geom = DESIGNS["vp"]
    P = make_path(path_name, 0.1, 0.2 if path_name == "circle" else 1.0)
    duration = 10.0 if budget == "quick" else P.duration
    run = simulate(P, "pc", geom, duration=duration, disturbances=Disturbances.off())
    every = max(1, len(run.mu) // (20 if budget == "quick" else 120))
    poses = run.mu[::every]
    try:
        frames, how = _mujoco_frames(geom, poses), "MuJoCo offscreen renderer"
    except Exception as e:  # no GL: the stick figure needs none
        print(f"animation: MuJoCo rendering unavailable ({e}); drawing a matplotlib stick figure", file=sys.stderr)
        frames, how = _stick_frames(geom, poses), "matplotlib stick figure"
    gif = out / "animation.gif"
    tmp = out / ".animation.gif.tmp"
    images = [Image.fromarray(f) for f in frames]
    images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=80, loop=0)
    os.replace(tmp, gif)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.imshow(frames[len(frames) // 2])
    ax.set_axis_off()
    ax.set_title(f"3-RPRS (design vp) on the {path_name}, PC, t = {run.t[::every][len(frames) // 2]:.1f} s")
    png = save_figure(fig, out / "animation_frame.png")
    print(f"animation: {len(frames)} frames by the {how}")
    for p in (gif, png):
        print(f"wrote {p}")
    return [gif, png]


if __name__ == "__main__":
    run_study(main, __doc__, "animation")
