"""A picture of the robot: the 3-RPRS following a path, rendered to a GIF.

    python -m studies.animation [--out results] [--quick] [--path polygon|circle | --trajectory FILE]
                                [--renderer auto|mujoco|matplotlib]

The closed-loop run (the CasADi plant, PC, design vp) is replayed in MuJoCo's offscreen
renderer (EGL by default, or whatever MUJOCO_GL names), each frame assembled from the
pose by our IK. ``--renderer matplotlib`` draws a 3-D stick figure instead and needs no
GL; ``auto`` (the default) falls back to it, with a message, when MuJoCo cannot render.
Writes animation.gif and animation_frame.png.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from rprs.control import Disturbances, path, simulate
from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import DESIGNS
from rprs.dynamics.paths import ReferencePath
from rprs.util.files import atomic_write

from ._io import pyplot, run_study, save_figure

RENDERERS = ("auto", "mujoco", "matplotlib")


def mujoco_frames(geom, poses, size=(480, 640)):
    """Frames (h, w, 3) of the MuJoCo model at each pose; raises where MuJoCo cannot render."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless; set only when a study renders
    import mujoco

    from rprs.control import mujoco_plant as mp

    model, data = mp.load(geom)
    renderer = mujoco.Renderer(model, *size)
    try:
        frames = []
        for mu in poses:
            mp.set_pose(model, data, geom, mu)
            renderer.update_scene(data, camera="view")
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def stick_frames(geom, poses):
    """Frames of a matplotlib 3-D stick figure at each pose (no GL needed)."""
    plt = pyplot()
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
        ax.set_box_aspect((1.8, 1.8, 0.6), zoom=1.0)
        ax.set_xticks([-0.8, -0.4, 0, 0.4, 0.8])  # at the default density the tick labels run together
        ax.set_yticks([-0.8, -0.4, 0, 0.4, 0.8])
        ax.set_zticks([0, 0.3, 0.6])
        ax.tick_params(labelsize=8)
        ax.set_xlabel("x (m)", fontsize=9)
        ax.set_ylabel("y (m)", fontsize=9)
        ax.set_zlabel("z (m)", fontsize=9)
        fig.subplots_adjust(left=0, right=0.94, bottom=0.04, top=1)  # the robot larger in its frame
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    return frames


def render(geom, poses, renderer: str = "auto"):
    """(frames, how): MuJoCo's renderer, the stick figure, or (auto) the first that works."""
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {', '.join(RENDERERS)}, got {renderer!r}")
    if renderer == "matplotlib":
        return stick_frames(geom, poses), "matplotlib stick figure"
    if renderer == "mujoco":
        return mujoco_frames(geom, poses), "MuJoCo offscreen renderer"
    try:
        return mujoco_frames(geom, poses), "MuJoCo offscreen renderer"
    except Exception as e:  # noqa: BLE001 - any GL failure; the stick figure needs none
        print(
            f"animation: MuJoCo cannot render here ({type(e).__name__}: {e}); drawing a matplotlib stick figure",
            file=sys.stderr,
        )
        return stick_frames(geom, poses), "matplotlib stick figure"


def main(out_dir="results", budget="full", path_name="polygon", renderer="auto", trajectory=None) -> list[Path]:
    """``trajectory``: a trajectory file (or a ``Trajectory``) to follow in place of the named path."""
    from PIL import Image

    from rprs.dynamics.trajectory import Trajectory, read_trajectory

    out = Path(out_dir)
    geom = DESIGNS["vp"]
    P: ReferencePath
    if trajectory is not None:
        P = trajectory if isinstance(trajectory, Trajectory) else read_trajectory(trajectory)
        path_name = P.name
    else:
        P = path(path_name, 0.1, 0.2 if path_name == "circle" else 1.0)
    duration = 10.0 if budget == "quick" else P.duration
    run = simulate(P, "pc", geom, duration=duration, disturbances=Disturbances.off())
    assert run.mu is not None and run.t is not None  # kept in memory: the run is not streamed
    every = max(1, len(run.mu) // (20 if budget == "quick" else 120))
    poses = run.mu[::every]
    frames, how = render(geom, poses, renderer)
    images = [Image.fromarray(f) for f in frames]
    gif = atomic_write(
        out / "animation.gif",
        lambda tmp: images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=80, loop=0),
    )
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.imshow(frames[len(frames) // 2])
    ax.set_axis_off()
    ax.set_title(f"3-RPRS (design vp) on the {path_name}, PC, t = {run.t[::every][len(frames) // 2]:.1f} s")
    png = save_figure(fig, out / "animation_frame.png")
    print(f"animation: {len(frames)} frames by the {how}")
    for p in (gif, png):
        print(f"wrote {p}")
    return [gif, png]


def _trajectory(text: str):
    """--trajectory FILE, read when the arguments are (a bad file is a bad argument: exit 2, row and column named)."""
    import argparse

    from rprs.dynamics.trajectory import read_trajectory

    try:
        return read_trajectory(text)
    except (OSError, ValueError) as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _options(ap):
    w = ap.add_mutually_exclusive_group()
    w.add_argument("--path", dest="path_name", choices=["polygon", "circle"], default="polygon")
    w.add_argument(
        "--trajectory",
        type=_trajectory,
        metavar="FILE",
        help="follow a trajectory file (t, X Y Z in m, ALPHA BETA GAMMA in deg) in place of a path",
    )
    ap.add_argument(
        "--renderer",
        choices=RENDERERS,
        default="auto",
        help="mujoco (EGL), matplotlib (no GL), or auto: MuJoCo, else matplotlib",
    )


if __name__ == "__main__":
    run_study(main, __doc__, "animation", extra=_options)
