"""The camera model's per-frame pipeline as it was before the 2026-12-20 speed-up (commit 50606bd),
the reference the fast path is tested against (tests/world/test_camera_speed.py).

:class:`ReferenceRenderer` is the current :class:`DegradedRenderer` with the pieces the speed-up
rewrote put back as they were: the exposure samples as an array (``exposure_samples``), the
motion-blur accumulation over the whole phase templates, the window's edge replication and the
bubbles' box coordinates by fancy indexing / stacking, the frame hashes one by one, the sensor
stage over blocks gathered as (n, 8, 8, 3) and JPEG through ``Image.save`` / ``Image.frombytes`` in
rows of at most 128 blocks. What the speed-up left alone (static layer, affine map, pools, noise
tables, the sprite's weights for one sample, the defocus window's blur) is shared; the robot's and the
bubbles' compositing (``_paint_robot``, ``_bubbles``, which session 4 split into the pieces the batched
path shares) are kept here as they were before that split. Not for use outside the tests."""

from __future__ import annotations

import math

import numpy as np

from sourceseek.world.camera_pipeline import DegradedRenderer, frame_hash, jpeg_roundtrip

_RT_LEN = 1 << 16
_JPEG_ROW_BLOCKS = 128
_PHASES = 16


def jpeg_blocks(blocks: np.ndarray, quality: int) -> np.ndarray:
    """JPEG round trip of (n, 8, 8, 3) uint8 blocks, packed into rows of at most 128 blocks."""
    n = len(blocks)
    c = min(n, _JPEG_ROW_BLOCKS)
    rows = -(-n // c)
    if rows * c != n:
        blocks = np.concatenate([blocks, np.zeros((rows * c - n, 8, 8, 3), np.uint8)])
    grid = blocks.reshape(rows, c, 8, 8, 3).transpose(0, 2, 1, 3, 4).reshape(rows * 8, c * 8, 3)
    dec = jpeg_roundtrip(grid, quality)
    return dec.reshape(rows, 8, c, 8, 3).transpose(0, 2, 1, 3, 4).reshape(rows * c, 8, 8, 3)[:n]


class ReferenceRenderer(DegradedRenderer):
    """The pre-speed-up per-frame path on the same camera (same tables, pools and seeds)."""

    def render_at(self, x, y, velocity, frame_index):
        return self.render(self.exposure_samples((x, y), velocity), frame_index)

    def _robot_weights(self, pts, i0, i1, j0, j1):
        pts = np.asarray(pts, dtype=np.float64)
        s = self.cam.scale
        K = len(pts)
        if K == 1:
            return self._sprite_weights(self._xc32[j0:j1], self._yc32[i0:i1], pts[:, 0], pts[:, 1])[0]
        T, R = self._streak_templates()
        cells = []
        for x, y in (pts * s).tolist():
            jx, jy = math.floor(x), math.floor(y)
            cells.append((jx, jy, min(int((x - jx) * _PHASES), _PHASES - 1),
                          min(int((y - jy) * _PHASES), _PHASES - 1)))
        jxs = [c[0] for c in cells]
        jys = [c[1] for c in cells]
        bmin, amin = min(jxs), min(jys)
        a0, b0 = amin - R, bmin - R
        acc = np.zeros((4, max(jys) - amin + 2 * R + 1, max(jxs) - bmin + 2 * R + 1), np.float32)
        acc[0] = K
        n = 2 * R + 1
        for jx, jy, qx, qy in cells:
            acc[:, jy - amin:jy - amin + n, jx - bmin:jx - bmin + n] += T[qy, qx]
        m = acc[:, i0 - a0:i1 - a0, j0 - b0:j1 - b0]
        m *= np.float32(1.0 / K)
        return m

    def _paint_robot(self, F: np.ndarray, pts):  # frozen as of 5b3beb1 (session 4 split it up)
        """Composite the (motion-blurred) robot into the pre-sensor frame F; returns the rectangle
        (i0, i1, j0, j1) of F that changed, or None.

        The patch is the scene composited with the sprite (weights from :meth:`_robot_weights`),
        affine-mapped; with defocus the frame differs from the blurred static layer within the
        kernel radius of the patch, and that window is re-blurred from the scene around it
        (:meth:`SeparableKernel.apply_small`)."""
        if isinstance(pts, np.ndarray):
            pts = [tuple(p) for p in pts.tolist()]
        i0, i1, j0, j1 = self._patch_bounds(pts)
        if j0 >= j1 or i0 >= i1:
            return None
        m = self._robot_weights(pts, i0, i1, j0, j1)
        base = self.scene[i0:i1, j0:j1]
        kr = self.kr
        hw = m.shape[1] * m.shape[2]
        patch = base * m[0][..., None]
        patch += (self._sprite_rgb @ m[1:].reshape(3, hw)).T.reshape(base.shape)
        if not self.identity_affine:
            patch *= self.G[i0:i1, j0:j1]
            patch += self.O[i0:i1, j0:j1]
        if kr == 0:
            F[i0:i1, j0:j1] = patch
            return i0, i1, j0, j1
        # the blurred frame differs from the blurred static layer within kr of the patch; that
        # output needs the scene within 2 kr (edge-replicated beyond the image, as for the static layer)
        H, W = self.H, self.W
        oi0, oi1, oj0, oj1 = max(0, i0 - kr), min(H, i1 + kr), max(0, j0 - kr), min(W, j1 + kr)
        wi0, wi1, wj0, wj1 = oi0 - kr, oi1 + kr, oj0 - kr, oj1 + kr
        ci0, ci1, cj0, cj1 = max(0, wi0), min(H, wi1), max(0, wj0), min(W, wj1)
        win = self.scene_aff[ci0:ci1, cj0:cj1].copy()
        win[i0 - ci0:i1 - ci0, j0 - cj0:j1 - cj0] = patch
        if (ci0, ci1, cj0, cj1) != (wi0, wi1, wj0, wj1):  # edge replication beyond the image ('nearest')
            win = self._replicate_edges(win, wi0, wi1, wj0, wj1, ci0, cj0)
        F[oi0:oi1, oj0:oj1] = self.kernel.apply_small(win)
        return oi0, oi1, oj0, oj1

    def _replicate_edges(self, win, wi0, wi1, wj0, wj1, ci0, cj0):
        rows = np.clip(np.arange(wi0, wi1), 0, self.H - 1) - ci0
        cols = np.clip(np.arange(wj0, wj1), 0, self.W - 1) - cj0
        return win[rows[:, None], cols[None, :]]

    def _bubbles(self, F: np.ndarray, bubbles) -> list:  # frozen as of 5b3beb1 (session 4 split it up)
        """Composite the bubbles onto F; their alphas are computed in one batch over boxes of a
        common size. Returns the boxes (i0, i1, j0, j1) they changed."""
        s = self.cam.scale
        boxes = []
        for b in bubbles:
            r = b.radius + 1.0 / s
            j0 = max(0, int(math.floor((b.x - r) * s)))
            j1 = min(self.W, int(math.ceil((b.x + r) * s)) + 1)
            i0 = max(0, int(math.floor((b.y - r) * s)))
            i1 = min(self.H, int(math.ceil((b.y + r) * s)) + 1)
            if j0 < j1 and i0 < i1:
                boxes.append((i0, i1, j0, j1, b))
        if not boxes:
            return []
        hm = max(i1 - i0 for i0, i1, _, _, _ in boxes)
        wm = max(j1 - j0 for _, _, j0, j1, _ in boxes)
        if wm > len(self._xe) - self.W or hm > len(self._ye) - self.H:  # (a bubble larger than planned for)
            self._xe = (np.arange(self.W + wm) + 0.5).astype(np.float32) / np.float32(s)
            self._ye = (np.arange(self.H + hm) + 0.5).astype(np.float32) / np.float32(s)
        xs, ys = self._box_coordinates(boxes, hm, wm)
        par = np.array([(b.x, b.y, -b.opacity * s, b.opacity * (0.5 + b.radius * s), b.opacity)
                        for *_, b in boxes], np.float32).T
        xs -= par[0][:, None]
        ys -= par[1][:, None]
        par = par[2:]
        xs *= xs
        ys *= ys
        d = xs[:, None, :] + ys[:, :, None]
        np.sqrt(d, out=d)
        d *= par[0][:, None, None]
        d += par[1][:, None, None]
        np.maximum(d, 0, out=d)
        np.minimum(d, par[2][:, None, None], out=d)  # a = opacity * clip(0.5 - (dist - radius) * s, 0, 1)
        a = d[..., None]
        rects = []
        for k, (i0, i1, j0, j1, _) in enumerate(boxes):
            f = F[i0:i1, j0:j1]
            t = self.bubble_rgb[i0:i1, j0:j1] - f
            t *= a[k, :i1 - i0, :j1 - j0]
            f += t
            rects.append((i0, i1, j0, j1))
        return rects

    def _box_coordinates(self, boxes, hm, wm):
        return (np.stack([self._xe[j0:j0 + wm] for _, _, j0, _, _ in boxes]),
                np.stack([self._ye[i0:i0 + hm] for i0, _, _, _, _ in boxes]))

    def render(self, pts: np.ndarray | None, frame_index: int) -> np.ndarray:
        F, rects = self.pre_noise(pts, frame_index)
        # background: each 8-row band of the frame from one of the M precomputed realisations
        if self.M > 1:
            o1 = frame_hash(self.seed, frame_index, 1) % _RT_LEN
            out = self.pool[self.rtab[o1:o1 + self.nbh], self.band_ids].reshape(self.Hp, self.Wp, 3)
        else:
            out = self.pool[0].reshape(self.Hp, self.Wp, 3).copy()
        if len(rects) == 1 and self.quality is None:  # one rectangle: process it in place
            i0, i1, j0, j1 = rects[0]
            f = F[i0:i1, j0:j1]
            if self.noise_ab is not None:
                o2 = frame_hash(self.seed, frame_index, 2) % self.z_len
                f = self._noisy(f, self.ztab[o2:o2 + f.size].reshape(f.shape))
            out[i0:i1, j0:j1] = self._quantise(f)
        elif rects:  # gather the dirty 8 x 8 blocks, noise, quantise (and JPEG) them together
            dirty = np.zeros((self.nbh, self.nbw), bool)
            for i0, i1, j0, j1 in rects:
                dirty[i0 // 8:i1 // 8, j0 // 8:j1 // 8] = True
            bi, bj = np.nonzero(dirty)
            f = F.reshape(self.nbh, 8, self.nbw, 8, 3)[bi, :, bj]  # (n, 8, 8, 3)
            if self.noise_ab is not None:
                o2 = frame_hash(self.seed, frame_index, 2) % self.z_len
                f = self._noisy(f, self.ztab[o2:o2 + f.size].reshape(f.shape))
            u = self._quantise(f)
            if self.quality is not None:
                u = jpeg_blocks(u, self.quality)
            out.reshape(self.nbh, 8, self.nbw, 8, 3)[bi, :, bj] = u
        img = out
        if self.Hp != self.H or self.Wp != self.W:
            img = np.ascontiguousarray(img[:self.H, :self.W])
        return img


def reference_for(pipe: DegradedRenderer) -> ReferenceRenderer:
    """A :class:`ReferenceRenderer` on the same built state as ``pipe`` (tables, pools, static
    layers: no second build), with its own work buffer."""
    ref = ReferenceRenderer.__new__(ReferenceRenderer)
    ref.__dict__.update(pipe.__dict__)
    ref._work = pipe.pre_pad.copy()
    ref._work_t = ref._work.reshape(pipe.nbh, 8, pipe.nbw, 8, 3).transpose(1, 0, 2, 3, 4)
    ref._painted = []
    ref._dirty = np.zeros_like(pipe._dirty)
    return ref
