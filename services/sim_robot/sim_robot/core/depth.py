"""A RealSense-like depth sensor: what the camera reports of the exact depth.

Ideal inside the range (0 outside), or with :class:`~sim_robot.core.world.DepthNoise`: z²
Gaussian noise (i.i.d. per pixel, taken at a random offset from a table of four frames' worth of
normals drawn once per sensor), the stereo occlusion band, edge holes, dropout.
"""

from __future__ import annotations

import numpy as np

from sim_robot.core.world import CameraSpec

_FAR = 1e4  # stands in for "no hit" where depths are compared
_SHADOW_MARGIN_PX = 0.5  # disparity slack before a pixel counts as hidden from the 2nd imager
_NORMAL_TABLE_FRAMES = 4  # frames' worth of standard normals drawn once, for the z² noise


class SensorDepth:
    """Turn exact depth into a camera's depth image, with its noise model."""

    def __init__(self, camera: CameraSpec, *, seed: int | None = None) -> None:
        """Draw the noise table; ``seed`` overrides the camera noise model's seed."""
        self.camera = camera
        width, height = camera.width, camera.height
        self.fx = camera.intrinsics[0]
        self._columns = np.arange(width, dtype=np.float32)[None, :]
        noise_seed = camera.noise.seed if camera.noise is not None else 0
        self._rng = np.random.default_rng(noise_seed if seed is None else seed)
        # Drawing 300 000 normals costs ~8 ms a frame; a frame takes its i.i.d. normals from a
        # table of several frames' worth at a random offset instead (~1 ms).
        self._normals = (
            self._rng.standard_normal(_NORMAL_TABLE_FRAMES * width * height, dtype=np.float32)
            if camera.noise is not None and camera.noise.sigma_c > 0.0
            else np.zeros(0, dtype=np.float32)
        )

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """Turn exact depth (inf = no hit) into what the camera reports (0 = invalid)."""
        cam = self.camera
        lo, hi = cam.depth.min, cam.depth.max
        out = np.where((z >= lo) & (z <= hi), z, np.float32(0.0))
        noise = cam.noise
        if noise is None:
            return out
        rng = self._rng
        if noise.sigma_c > 0.0:
            offset = int(rng.integers(0, self._normals.size - out.size + 1))
            normals = self._normals[offset : offset + out.size].reshape(out.shape)
            out += normals * (noise.sigma_c * out * out)
            out[(out < lo) | (out > hi)] = 0.0
        finite = np.minimum(z, np.float32(_FAR))
        drop = np.zeros(out.shape, dtype=bool)
        if noise.baseline > 0.0:
            # Seen from the second imager (baseline to the right) a nearer surface shifts
            # further left and hides the pixels it lands on: u is hidden when some u' > u has
            # disparity(u') − u' ≥ disparity(u) − u (+ a margin).
            g = (self.fx * noise.baseline) / finite - self._columns
            ahead = np.maximum.accumulate(g[:, ::-1], axis=1)[:, ::-1]
            drop[:, :-1] = ahead[:, 1:] > g[:, :-1] + _SHADOW_MARGIN_PX
        if noise.edge_dropout > 0.0:
            inner = drop[1:-1, 1:-1]  # the image border has no full 3×3 neighbourhood
            edges = np.flatnonzero(_max3(finite) > (1.0 + noise.edge_jump) * _min3(finite))
            chosen = edges[rng.random(edges.size, dtype=np.float32) < noise.edge_dropout]
            rows, cols = np.divmod(chosen, inner.shape[1])
            inner[rows, cols] = True
        if noise.dropout > 0.0:
            n = int(rng.binomial(out.size, noise.dropout))
            drop.flat[rng.integers(0, out.size, n)] = True
        out[drop] = 0.0
        return out


def _max3(a: np.ndarray) -> np.ndarray:
    """Return the maximum over each inner pixel's 3×3 neighbourhood ((H − 2) × (W − 2))."""
    row = np.maximum(a[:, :-2], a[:, 1:-1])
    np.maximum(row, a[:, 2:], out=row)
    out: np.ndarray = np.maximum(row[:-2], row[1:-1])
    np.maximum(out, row[2:], out=out)
    return out


def _min3(a: np.ndarray) -> np.ndarray:
    """Return the minimum over each inner pixel's 3×3 neighbourhood ((H − 2) × (W − 2))."""
    row = np.minimum(a[:, :-2], a[:, 1:-1])
    np.minimum(row, a[:, 2:], out=row)
    out: np.ndarray = np.minimum(row[:-2], row[1:-1])
    np.minimum(out, row[2:], out=out)
    return out
