"""The camera model's per-frame pipeline (see :mod:`.camera_model` for the physics and order).

Speed (a frame must cost well under 0.2 ms at scale 2): everything that does not move is done
once per camera.

* The scene affine map: shadow band, contrast, haze (uniform and band), glare and light level
  are all per-pixel affine, ``I' = G(x) * I + O(x)``; G and O are precomputed, applied to the
  static layer once and to the robot's patch (and the bubbles' colour) per frame.
* Optics: the static layer is defocused once; per frame only the robot's neighbourhood is
  re-blurred, from the unblurred scene over a window one kernel radius wider (exact: the
  blurred frame differs from the blurred static layer only there).
* Sensor noise and JPEG: the static layer is noised, quantised and JPEG-compressed in
  ``pool_size`` realisations; each 8 x 8 block of a frame takes one realisation, chosen from
  (seed, frame). The blocks that the robot or a bubble touches are noised afresh (from a seeded
  table of normals at a per-frame offset), quantised and JPEG-compressed together (packed side
  by side into one small image: with 4:4:4 chroma JPEG blocks are independent, so this is the
  same as compressing the whole frame).

All randomness comes from ``numpy.random.default_rng([seed, stream, ...])`` tables built once and
offsets hashed from (seed, frame index) (splitmix64): a frame is a pure function of
(camera, seed, frame index, robot position, velocity).
"""

from __future__ import annotations

import io
import math

import numpy as np

from .camera_model import CameraModel

_M64 = (1 << 64) - 1
_STREAM_POOL, _STREAM_BLOCKS, _STREAM_Z, _STREAM_PLACE = 0xCA3E01, 0xCA3E02, 0xCA3E03, 0xCA3E04
_RT_LEN = 1 << 16
_Z_LEN = 1 << 20
_JPEG_ROW_BLOCKS = 128
_MAX_STREAK_SAMPLES = 64


def _splitmix(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def frame_hash(seed: int, frame_index: int, stream: int) -> int:
    """A 64-bit hash of (seed, frame index, stream)."""
    return _splitmix(_splitmix(_splitmix(int(seed) & _M64) ^ (int(frame_index) & _M64)) ^ stream)


def jpeg_roundtrip(img: np.ndarray, quality: int) -> np.ndarray:
    """Encode an (H, W, 3) uint8 image as JPEG (Pillow, ``quality``, 4:4:4) and decode it.
    The decode calls Pillow's JPEG decoder directly (``Image.frombytes(..., "jpeg")``), which skips
    the file-header parsing of ``Image.open`` (same pixels, tested)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality), subsampling=0)
    return np.asarray(Image.frombytes("RGB", (img.shape[1], img.shape[0]), buf.getvalue(), "jpeg", "RGB", ""))


def jpeg_roundtrip_reference(img: np.ndarray, quality: int) -> np.ndarray:
    """:func:`jpeg_roundtrip` through ``Image.open`` (the ordinary file path; for tests)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality), subsampling=0)
    with Image.open(io.BytesIO(buf.getvalue())) as im:
        return np.asarray(im.convert("RGB"))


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


def disc_kernel(radius_render_px: float) -> np.ndarray:
    """Normalised anti-aliased disc (pillbox) of the given radius (render px)."""
    r = float(radius_render_px)
    k = int(math.ceil(r + 0.5))
    ii, jj = np.mgrid[-k:k + 1, -k:k + 1]
    w = np.clip(r + 0.5 - np.hypot(ii, jj), 0.0, 1.0)
    return w / w.sum()


class SeparableKernel:
    """A 2-D kernel as an exact sum of separable terms (its SVD, singular values below 1e-7 of
    the largest dropped), applied as 'valid' correlations: ``apply(x)`` of an (h, w, 3) array
    gives (h - 2r, w - 2r, 3)."""

    def __init__(self, kernel: np.ndarray):
        u, sv, vt = np.linalg.svd(np.asarray(kernel, dtype=np.float64))
        keep = sv > 1e-7 * sv[0]
        self.cols = [(u[:, i] * sv[i]).astype(np.float32) for i in np.flatnonzero(keep)]
        self.rows = [vt[i].astype(np.float32) for i in np.flatnonzero(keep)]
        self.r = kernel.shape[0] // 2
        self.kernel = kernel

    def apply(self, x: np.ndarray) -> np.ndarray:
        from scipy.ndimage import correlate1d

        r = self.r
        out = None
        for c, w in zip(self.cols, self.rows):
            t = correlate1d(x, c, axis=0, mode="nearest")[r:x.shape[0] - r]
            t = correlate1d(t, w, axis=1, mode="nearest")[:, r:x.shape[1] - r]
            out = t if out is None else out + t
        return out

    def apply_nearest(self, x: np.ndarray) -> np.ndarray:
        """Same-size correlation with edge replication ('nearest' boundary)."""
        r = self.r
        return self.apply(np.pad(x, ((r, r), (r, r), (0, 0)), mode="edge"))


def _edge(y: np.ndarray, x0: float, amp: float, height: float, phases) -> np.ndarray:
    """An irregular vertical edge x = x0 + wobble(y) (three seeded sinusoids)."""
    w = sum(np.sin(2 * np.pi * (f * y / height) + ph) / f for f, ph in zip((1, 2, 3), phases)) / 1.833
    return x0 + amp * w


def _sigmoid(z):
    return 0.5 * (1.0 + np.tanh(0.5 * z))


class DegradedRenderer:
    """Renders frames through a :class:`CameraModel` for one :class:`~sourceseek.world.Camera`."""

    def __init__(self, camera, model: CameraModel, seed: int):
        from .background import load_background

        self.cam = camera
        self.model = model
        self.seed = int(seed)
        s = camera.scale
        H, W = camera.height, camera.width
        self.H, self.W = H, W
        place = np.random.default_rng([self.seed & 0xFFFFFFFF, _STREAM_PLACE])
        phases = place.uniform(0, 2 * math.pi, (4, 3))
        glare_xy = place.uniform(0.1, 0.9, 2)
        X = ((np.arange(W) + 0.5) / s)[None, :]
        Y = ((np.arange(H) + 0.5) / s)[:, None]
        mw, mh = camera.map_width, camera.map_height
        rg = model.regions
        wedge = rg.edge_px / 4.4  # logistic 10-90 % over edge_px
        amp = 0.04 * mw

        def band(span, ph_a, ph_b):
            e0 = _edge(Y, span[0] * mw, amp, mh, ph_a)
            e1 = _edge(Y, span[1] * mw, amp, mh, ph_b)
            return (_sigmoid((X - e0) / wedge) * _sigmoid((e1 - X) / wedge))[..., None]

        # ---- scene radiance (pre-affine): static layer, with the second texture if any
        if rg.texture is not None:
            tex = load_background(rg.texture, W, H).astype(np.float32)
            m = _sigmoid((X - _edge(Y, rg.TEXTURE_SEAM * mw, amp, mh, phases[3])) / wedge)[..., None]
            mixed = camera.background_rgb.astype(np.float32) * (1 - m) + tex * m
            self.scene = camera._build_static(mixed.astype(np.float32)).astype(np.float32)
        else:
            self.scene = camera._static_f
        # ---- the affine map I' = G I + O
        G = np.ones((H, W, 1))
        O = np.zeros((H, W, 3))
        if rg.shadow > 0:
            a = 1.0 - rg.shadow * band(rg.SHADOW_SPAN, phases[0], phases[1])
            G, O = G * a, O * a
        c = model.lighting.contrast
        if c != 1.0:
            mean = (G * self.scene + O).mean(axis=(0, 1))
            G, O = G * c, O * c + (1 - c) * mean
        if model.haze.active or rg.haze_band > 0:
            t = (1.0 - model.haze.density) * (1.0 - rg.haze_band * band(rg.HAZE_SPAN, phases[2], phases[2][::-1]))
            G, O = G * t, O * t + (1 - t) * np.asarray(model.haze.airlight)
        if model.glare.active:
            sd = model.glare.width_frac * math.hypot(mw, mh)
            gx, gy = glare_xy[0] * mw, glare_xy[1] * mh
            O = O + 255.0 * model.glare.strength * np.exp(-((X - gx) ** 2 + (Y - gy) ** 2) / (2 * sd * sd))[..., None]
        L = model.lighting.light
        if L != 1.0:
            G, O = G * L, O * L
        self.G = np.ascontiguousarray(G, dtype=np.float32)
        self.O = np.ascontiguousarray(O, dtype=np.float32)
        self.identity_affine = bool(np.all(self.G == 1) and np.all(self.O == 0))
        # ---- optics
        self.kernel = None
        self.kr = 0
        if model.defocus.active:
            k = disc_kernel(model.defocus.radius_px * s)
            if k.shape[0] > 1:
                self.kernel = SeparableKernel(k)
                self.kr = self.kernel.r
        pre = self.scene * self.G + self.O if not self.identity_affine else self.scene.astype(np.float32)
        pre = self._blur(pre)
        # ---- block layout (8 x 8, padded by edge replication)
        self.Hp, self.Wp = -(-H // 8) * 8, -(-W // 8) * 8
        self.nbh, self.nbw = self.Hp // 8, self.Wp // 8
        self.nb = self.nbh * self.nbw
        self.pre_pad = np.pad(pre, ((0, self.Hp - H), (0, self.Wp - W), (0, 0)), mode="edge").astype(np.float32)
        self.noise_ab = model.noise.variance_coefficients() if model.noise.active else None
        self.quality = model.jpeg.quality
        M = model.pool_size if self.noise_ab is not None else 1
        self.M = M
        pool = np.empty((M, self.nbh, 8, self.Wp, 3), np.uint8)
        for m in range(M):
            f = self.pre_pad
            if self.noise_ab is not None:
                z = np.random.default_rng([self.seed & 0xFFFFFFFF, _STREAM_POOL, m]).standard_normal(
                    f.shape, dtype=np.float32)
                f = self._noisy(f, z)
            u = self._quantise(f)
            if self.quality is not None:
                u = jpeg_roundtrip(u, self.quality)
            pool[m] = u.reshape(self.nbh, 8, self.Wp, 3)
        self.pool = pool
        if M > 1:
            self.rtab = np.random.default_rng([self.seed & 0xFFFFFFFF, _STREAM_BLOCKS]).integers(
                0, M, _RT_LEN + self.nbh).astype(np.intp)
            self.band_ids = np.arange(self.nbh, dtype=np.intp)
        if self.noise_ab is not None:
            self.z_len = max(_Z_LEN, 4 * self.nb * 192)
            self.ztab = np.random.default_rng([self.seed & 0xFFFFFFFF, _STREAM_Z]).standard_normal(
                self.z_len + self.nb * 192, dtype=np.float32)
        from .render import DECK_RGB, HULL_RGB, OUTLINE_RGB

        self._rgb = (OUTLINE_RGB.astype(np.float32), HULL_RGB.astype(np.float32), DECK_RGB.astype(np.float32))

    # ------------------------------------------------------------------ helpers
    def _blur(self, img: np.ndarray) -> np.ndarray:
        if self.kernel is None:
            return img
        return self.kernel.apply_nearest(img)

    def _noisy(self, f: np.ndarray, z: np.ndarray) -> np.ndarray:
        a, b = self.noise_ab
        return f + np.sqrt(np.maximum(f, 0.0) * np.float32(a) + np.float32(b)) * z

    @staticmethod
    def _quantise(f: np.ndarray) -> np.ndarray:
        g = np.clip(f, 0.0, 255.0)
        g += 0.5
        return g.astype(np.uint8)

    # ------------------------------------------------------------------ the robot
    def default_velocity(self, frame_index: int) -> tuple[float, float]:
        """The velocity used when ``render`` gets none: the motion-blur speed (default the
        dither's a*omega) in a direction drawn from (seed, frame)."""
        mb = self.model.motion_blur
        speed = self.cam.dither_speed_px_s if mb.speed_px_s is None else mb.speed_px_s
        ang = 2 * math.pi * (frame_hash(self.seed, frame_index, 3) / 2.0 ** 64)
        return speed * math.cos(ang), speed * math.sin(ang)

    def exposure_samples(self, p, velocity) -> np.ndarray:
        """Robot positions (K, 2) sampled at the midpoints of K equal slices of the exposure,
        centred on p (the mid-exposure position): p + v * T * ((k + 0.5) / K - 0.5)."""
        T = self.model.motion_blur.exposure_s
        p = np.asarray(p, dtype=np.float64)
        if T <= 0:
            return p[None, :]
        streak = np.asarray(velocity, dtype=np.float64) * T
        length = float(np.hypot(*streak)) * self.cam.scale
        if length == 0:
            return p[None, :]
        K = int(min(_MAX_STREAK_SAMPLES, max(2, math.ceil(length / 0.5) + 1)))
        u = (np.arange(K) + 0.5) / K - 0.5
        return p[None, :] + u[:, None] * streak[None, :]

    def _paint_robot(self, F: np.ndarray, pts: np.ndarray):
        cam = self.cam
        s = cam.scale
        g = cam.sprite
        r = cam._reach
        H, W = self.H, self.W
        j0 = max(0, int(math.floor((pts[:, 0].min() - r) * s)))
        j1 = min(W, int(math.ceil((pts[:, 0].max() + r) * s)) + 1)
        i0 = max(0, int(math.floor((pts[:, 1].min() - r) * s)))
        i1 = min(H, int(math.ceil((pts[:, 1].max() + r) * s)) + 1)
        if j0 >= j1 or i0 >= i1:
            return None
        f32 = np.float32
        dx = (cam._xc[j0:j1][None, None, :] - pts[:, 0][:, None, None]).astype(f32)
        dy = (cam._yc[i0:i1][None, :, None] - pts[:, 1][:, None, None]).astype(f32)
        ex = np.maximum(np.abs(dx) - f32(g.half_len), f32(0))
        d_seg = np.sqrt(ex * ex + dy * dy)
        d_seg *= f32(-s)
        a_out = np.clip(d_seg + f32(0.5 + (g.beam_radius + g.outline) * s), 0, 1)
        a_hull = np.clip(d_seg + f32(0.5 + g.beam_radius * s), 0, 1)
        a_deck = np.clip(f32(0.5 + g.deck_radius * s) - np.sqrt(dx * dx + dy * dy) * f32(s), 0, 1)
        # layered compositing, expanded: c = base*(1-ao)(1-ah)(1-ad) + O*ao(1-ah)(1-ad) + H*ah(1-ad) + D*ad,
        # averaged over the exposure samples (weights are per pixel, colours per channel)
        nd = 1 - a_deck
        w_h = a_hull * nd
        w_o = a_out * (nd - w_h)
        w_b = nd - w_h - w_o
        if len(pts) > 1:
            w_b, w_o, w_h, w_d = w_b.mean(axis=0), w_o.mean(axis=0), w_h.mean(axis=0), a_deck.mean(axis=0)
        else:
            w_b, w_o, w_h, w_d = w_b[0], w_o[0], w_h[0], a_deck[0]
        out_rgb, hull_rgb, deck_rgb = self._rgb
        base = self.scene[i0:i1, j0:j1]
        patch = (base * w_b[..., None] + out_rgb * w_o[..., None] + hull_rgb * w_h[..., None]
                 + deck_rgb * w_d[..., None])
        kr = self.kr
        if kr == 0:
            if not self.identity_affine:
                patch = patch * self.G[i0:i1, j0:j1] + self.O[i0:i1, j0:j1]
            F[i0:i1, j0:j1] = patch
            return i0, i1, j0, j1
        # the blurred frame differs from the blurred static layer within kr of the patch; that
        # output needs the scene within 2 kr (edge-replicated beyond the image, as for the static layer)
        oi0, oi1, oj0, oj1 = max(0, i0 - kr), min(H, i1 + kr), max(0, j0 - kr), min(W, j1 + kr)
        wi0, wi1, wj0, wj1 = oi0 - kr, oi1 + kr, oj0 - kr, oj1 + kr
        ci0, ci1, cj0, cj1 = max(0, wi0), min(H, wi1), max(0, wj0), min(W, wj1)
        win = self.scene[ci0:ci1, cj0:cj1].copy()
        win[i0 - ci0:i1 - ci0, j0 - cj0:j1 - cj0] = patch
        if not self.identity_affine:
            win = win * self.G[ci0:ci1, cj0:cj1] + self.O[ci0:ci1, cj0:cj1]
        pads = ((ci0 - wi0, wi1 - ci1), (cj0 - wj0, wj1 - cj1), (0, 0))
        if any(a or b for a, b in pads[:2]):
            win = np.pad(win, pads, mode="edge")
        F[oi0:oi1, oj0:oj1] = self.kernel.apply(win)
        return oi0, oi1, oj0, oj1

    # ------------------------------------------------------------------ frame
    def pre_noise(self, pts: np.ndarray | None, frame_index: int):
        """The frame before the sensor, padded (Hp, Wp, 3) float32, and the dirty-block mask."""
        F = self.pre_pad.copy()
        dirty = np.zeros((self.nbh, self.nbw), bool)
        if pts is not None:
            rect = self._paint_robot(F, pts)
            if rect is not None:
                dirty[rect[0] // 8:-(-rect[1] // 8), rect[2] // 8:-(-rect[3] // 8)] = True
        if self.cam.occlusion is not None:
            for b in self.cam.bubbles(frame_index):
                sl, a = self.cam._bubble_alpha(b)
                if sl is None:
                    continue
                a = a[..., None].astype(np.float32)
                col = self.G[sl] * np.float32(b.intensity) + self.O[sl]
                F[sl] += (col - F[sl]) * a
                dirty[sl[0].start // 8:-(-sl[0].stop // 8), sl[1].start // 8:-(-sl[1].stop // 8)] = True
        return F, dirty

    def render(self, pts: np.ndarray | None, frame_index: int) -> np.ndarray:
        F, dirty = self.pre_noise(pts, frame_index)
        # background: each 8-row band of the frame from one of the M precomputed realisations
        if self.M > 1:
            o1 = frame_hash(self.seed, frame_index, 1) % _RT_LEN
            out = self.pool[self.rtab[o1:o1 + self.nbh], self.band_ids]
        else:
            out = self.pool[0].copy()
        bi, bj = np.nonzero(dirty)
        if bi.size:
            Fd = F.reshape(self.nbh, 8, self.nbw, 8, 3)[bi, :, bj]  # (n, 8, 8, 3)
            if self.noise_ab is not None:
                o2 = frame_hash(self.seed, frame_index, 2) % self.z_len
                Fd = self._noisy(Fd, self.ztab[o2:o2 + Fd.size].reshape(Fd.shape))
            u = self._quantise(Fd)
            if self.quality is not None:
                u = jpeg_blocks(u, self.quality)
            out.reshape(self.nbh, 8, self.nbw, 8, 3)[bi, :, bj] = u
        img = out.reshape(self.Hp, self.Wp, 3)
        if self.Hp != self.H or self.Wp != self.W:
            img = np.ascontiguousarray(img[:self.H, :self.W])
        return img
