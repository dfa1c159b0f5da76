"""The 3-D flight as a moving picture: the path so far and the vehicle at its attitude, written
with matplotlib's animation writers (GIF through pillow, which matplotlib always brings; MP4
through ffmpeg where it is installed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.plots import style as st
from quadsmc.plots.style import plt


def write_animation(result: Any, path: str | Path, frames: int = 80, fps: int = 15) -> Path:
    """Write `path` (.gif, or .mp4 when ffmpeg exists): `frames` instants evenly spread over the
    flight, the reference dashed, the path flown so far, the vehicle's arms and thrust axis."""
    from matplotlib import animation

    from quadsmc.frames import pose_from_state

    path = Path(path)
    if path.suffix not in (".gif", ".mp4"):
        raise ValueError(f"animation: expected a .gif or .mp4 file name, got {path.name!r}")
    if path.suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise ValueError("animation: .mp4 needs ffmpeg (not found); write a .gif instead")
    X, R, t = result.X, result.reference, result.t
    n = X.shape[0]
    at = np.linspace(0, n - 1, max(2, min(frames, n))).astype(int)
    span = float(np.max(np.ptp(X[:, 0:6:2], axis=0))) if n > 1 else 1.0
    arm = 0.08 * max(span, 0.5)
    fig = plt.figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="3d")
    step = max(1, n // 2000)
    ax.plot(R[::step, 0], R[::step, 2], R[::step, 4], label="reference", **st.REFERENCE)
    flown, = ax.plot([], [], [], label="flown", **st.ACTUAL)
    arms = [ax.plot([], [], [], color=c, lw=2.5)[0] for c in ("#d95f02", "#d95f02", "#1b7837")]
    lo = np.minimum(X[:, 0:6:2].min(axis=0), R[:, 0:6:2].min(axis=0)) - arm
    hi = np.maximum(X[:, 0:6:2].max(axis=0), R[:, 0:6:2].max(axis=0)) + arm
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]), xlabel="$x$ [m]",
           ylabel="$y$ [m]", zlabel="$z$ [m]")
    ax.legend(loc="upper left")
    title = ax.set_title("")
    d = np.sqrt(0.5)
    ends = [((d, d, 0), (-d, -d, 0)), ((d, -d, 0), (-d, d, 0)), ((0, 0, 0), (0, 0, 0.8))]

    def draw(k: int) -> list[Any]:
        i = int(at[k])
        flown.set_data_3d(X[:i + 1:step, 0], X[:i + 1:step, 2], X[:i + 1:step, 4])
        pos, _, Rb, _ = pose_from_state(X[i])
        for line, (a, b) in zip(arms, ends, strict=True):
            pa, pb = pos + arm * (Rb @ np.array(a, float)), pos + arm * (Rb @ np.array(b, float))
            line.set_data_3d([pa[0], pb[0]], [pa[1], pb[1]], [pa[2], pb[2]])
        title.set_text(f"t = {t[i]:.2f} s")
        return [flown, *arms, title]

    anim = animation.FuncAnimation(fig, draw, frames=len(at), blit=False)
    writer: Any = (animation.FFMpegWriter(fps=fps) if path.suffix == ".mp4"
                   else animation.PillowWriter(fps=fps))
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=writer, dpi=80)
    plt.close(fig)
    return path
