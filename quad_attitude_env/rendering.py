"""Matplotlib rendering of the attitude: body axes, arms and rotors, and the reference attitude."""

from __future__ import annotations

import numpy as np

from .dynamics import euler_to_quat
from .params import QuadParams


def rotation_matrix(quat: np.ndarray) -> np.ndarray:
    """Body→world rotation matrix of a unit quaternion (qw, qx, qy, qz)."""
    w, x, y, z = quat
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class AttitudeRenderer:
    """Draws the quadrotor (solid) and the reference attitude (dashed) in a world NED frame shown z-up."""

    def __init__(self, params: QuadParams, mode: str, size_px: int = 400):
        import matplotlib

        if mode == "rgb_array":
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        self._plt = plt
        self.mode = mode
        self.fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
        self.ax = self.fig.add_subplot(projection="3d")
        x, y, _ = params.rotor_geometry
        self.rotors = np.stack((x, y, np.zeros(4)), axis=1)
        self.arm = params.arm

    def _draw_body(self, rot: np.ndarray, style: str, alpha: float) -> None:
        flip = np.diag([1.0, -1.0, -1.0])  # NED → display (x, −y, −z) so that up is up
        pts = (flip @ rot @ self.rotors.T).T
        for i, j in ((0, 2), (1, 3)):
            self.ax.plot(*zip(pts[i], pts[j]), style, color="k", alpha=alpha, lw=2)
        self.ax.scatter(*pts.T, color=["tab:red", "tab:gray", "tab:gray", "tab:gray"], alpha=alpha, s=40)
        for axis, color in zip(np.eye(3), ("tab:red", "tab:green", "tab:blue")):
            tip = flip @ rot @ (axis * self.arm * 1.2)
            self.ax.plot([0, tip[0]], [0, tip[1]], [0, tip[2]], style, color=color, alpha=alpha)

    def draw(self, quat: np.ndarray, reference_euler: np.ndarray, t: float):
        ax = self.ax
        ax.cla()
        lim = self.arm * 1.3
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(-lim, lim), xticks=[], yticks=[], zticks=[])
        ref_quat = euler_to_quat(reference_euler[None, :])[0]
        self._draw_body(rotation_matrix(ref_quat), "--", 0.35)
        self._draw_body(rotation_matrix(quat), "-", 1.0)
        ax.set_title(f"t = {t:5.2f} s   (dashed: reference)", fontsize=9)
        self.fig.canvas.draw()
        if self.mode == "human":
            self._plt.pause(0.001)
            return None
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return buf[..., :3].copy()

    def close(self) -> None:
        self._plt.close(self.fig)
