"""The camera model's per-frame pipeline (see :mod:`.camera_model` for the physics and order).

Speed (the target is 0.2 ms a frame at scale 2, everything on): everything that does not move is
done once per camera.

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

Per frame (measured 2026-12-20, everything on, ~0.3 ms CPU at scale 2, ``benchmarks/RESULTS.md``)
the cost is numpy's per-call overhead on small arrays and libjpeg's per-image set-up, so the
per-frame code keeps the calls few without changing any arithmetic (frames are byte-identical to
the path before, tests/world/test_camera_speed.py): the exposure samples and their template
cells in plain Python (:meth:`DegradedRenderer.render_at`), the phase templates cut to their
non-zero rows and columns, the dirty blocks gathered directly in the layout the JPEG codec takes
(8 rows x n blocks side by side), the background bands by one ``take``, and JPEG through Pillow's
codec objects without the file plumbing (:class:`JpegCodec`, ~0.08 ms of the frame, of which
libjpeg's own encode + decode set-up is most).

Batches (:meth:`DegradedRenderer.render_many`, :func:`render_requests`; session 4): the same frames, the
per-frame fixed costs paid once per chunk of frames (the motion-blur weights, the bubbles' alphas, the sensor
stage and JPEG of the dirty blocks, the background bands, the scatter); frames painted in their own work
slots, restored where painted; across renderers one JPEG round trip per quality (:func:`_sensor_stage`).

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
_MAX_STREAK_SAMPLES = 64
_STREAK_SPACING = 1.0  # render px between exposure samples (the sprite's edge ramp is 1 render px wide)
_PHASES = 16  # motion-blur samples are drawn on a 1/16-render-pixel grid (templates, see _streak_templates)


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
    """JPEG round trip of (n, 8, 8, 3) uint8 blocks, packed side by side into one 8-row image
    (with 4:4:4 chroma the blocks are independent: the same pixels as compressing each where it is)."""
    n = len(blocks)
    grid = np.ascontiguousarray(blocks.transpose(1, 0, 2, 3)).reshape(8, n * 8, 3)
    return jpeg_codec(quality)(grid).reshape(8, n, 8, 3).transpose(1, 0, 2, 3)


class JpegCodec:
    """The JPEG round trip of :func:`jpeg_roundtrip` (Pillow's libjpeg, ``quality``, 4:4:4) through
    Pillow's codec objects directly: the encoder configured exactly as ``Image.save`` configures it
    (its ``encoderconfig``, captured from one ordinary save at this quality) and the decoder that
    ``Image.frombytes(..., "jpeg")`` uses, without the file and image-object plumbing (~0.05 ms a
    call less). Built once per quality (:func:`jpeg_codec`); it checks itself against
    :func:`jpeg_roundtrip` on a test image (noise and smooth ramps) and falls back to that path
    if the two differ in any pixel or Pillow's private codec API is not there (``fast`` says which)."""

    def __init__(self, quality: int):
        self.quality = int(quality)
        self.fast = False
        try:
            from PIL import Image

            ref = Image.new("RGB", (8, 8))
            ref.save(io.BytesIO(), format="JPEG", quality=self.quality, subsampling=0)
            self._cfg = tuple(ref.encoderconfig)
            self._core = Image.core
            rng = np.random.default_rng(0x1BE6)
            test = np.empty((16, 8 * 40, 3), np.uint8)
            test[:8] = rng.integers(0, 256, (8, 8 * 40, 3))
            ramp = np.linspace(0, 255, 8 * 40)
            test[8:] = np.stack([ramp, ramp[::-1], np.full_like(ramp, 128)], axis=1)[None].astype(np.uint8)
            test[8:, ::7] = 250
            self.fast = bool(np.array_equal(self._roundtrip(test), jpeg_roundtrip(test, self.quality)))
        except Exception:  # noqa: BLE001 -- any failure of the private API: use the ordinary path
            self.fast = False

    def _roundtrip(self, img: np.ndarray) -> np.ndarray:
        h, w = img.shape[:2]
        ext = (0, 0, w, h)
        core = self._core
        im = core.new("RGB", (w, h))
        d = core.raw_decoder("RGB", "RGB")
        d.setimage(im, ext)
        if d.decode(img.tobytes())[0] >= 0:
            raise ValueError("raw decode: not enough image data")
        e = core.jpeg_encoder("RGB", "RGB", *self._cfg)
        try:
            e.setimage(im, ext)
            chunks = []
            while True:
                _, err, data = e.encode(3 * w * h + 4096)
                chunks.append(data)
                if err:
                    break
            if err < 0:
                raise OSError(f"JPEG encoder error {err}")
        finally:
            e.cleanup()
        out = core.new("RGB", (w, h))
        d = core.jpeg_decoder("RGB", "RGB", "")
        d.setimage(out, ext)
        st = d.decode(chunks[0] if len(chunks) == 1 else b"".join(chunks))
        d.cleanup()
        if st[0] >= 0 or st[1] != 0:
            raise ValueError("JPEG decode failed")
        e = core.raw_encoder("RGB", "RGB")
        e.setimage(out, ext)
        _, err, data = e.encode(3 * w * h + 16)
        if err <= 0:
            raise ValueError("raw encode incomplete")
        return np.frombuffer(data, np.uint8).reshape(h, w, 3)

    def __call__(self, img: np.ndarray) -> np.ndarray:
        """The decoded (H, W, 3) uint8 image (read-only when ``fast``)."""
        return self._roundtrip(img) if self.fast else jpeg_roundtrip(img, self.quality)


_CODECS: dict = {}


def jpeg_codec(quality: int) -> JpegCodec:
    """The process-wide :class:`JpegCodec` for ``quality``."""
    c = _CODECS.get(int(quality))
    if c is None:
        c = _CODECS[int(quality)] = JpegCodec(quality)
    return c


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
        self._cache: dict = {}

    def apply(self, x: np.ndarray) -> np.ndarray:
        from scipy.ndimage import correlate1d

        r = self.r
        out = None
        for c, w in zip(self.cols, self.rows):
            t = correlate1d(x, c, axis=0, mode="nearest")[r:x.shape[0] - r]
            t = correlate1d(t, w, axis=1, mode="nearest")[:, r:x.shape[1] - r]
            out = t if out is None else out + t
        return out

    def _matrices(self, h: int, w: int):
        key = (h, w)
        m = self._cache.get(key)
        if m is None:
            k = 2 * self.r + 1
            cv = np.zeros((len(self.cols), h - k + 1, h), np.float32)
            ch = np.zeros((len(self.rows), w, w - k + 1), np.float32)
            for t, (c, r) in enumerate(zip(self.cols, self.rows)):
                for i in range(h - k + 1):
                    cv[t, i, i:i + k] = c
                for j in range(w - k + 1):
                    ch[t, j:j + k, j] = r
            if len(self._cache) > 256:
                self._cache.clear()
            m = self._cache[key] = (cv[:, None], ch[:, None])
        return m

    def apply_small(self, x: np.ndarray) -> np.ndarray:
        """:meth:`apply` as two batched matrix products (banded matrices cached per window
        size): faster for the small windows of the per-frame robot patch."""
        cv, ch = self._matrices(x.shape[0], x.shape[1])
        t = np.matmul(cv, x.transpose(2, 0, 1)[None])  # (R, 3, h - 2r, w)
        return np.matmul(t, ch).sum(axis=0).transpose(1, 2, 0)  # (h - 2r, w - 2r, 3)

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
        self.scene_aff = (np.ascontiguousarray(self.scene * self.G + self.O, dtype=np.float32)
                          if not self.identity_affine else self.scene)
        pre = self._blur(self.scene_aff)
        # ---- block layout (8 x 8, padded by edge replication)
        self.Hp, self.Wp = -(-H // 8) * 8, -(-W // 8) * 8
        self.nbh, self.nbw = self.Hp // 8, self.Wp // 8
        self.nb = self.nbh * self.nbw
        self.pre_pad = np.pad(pre, ((0, self.Hp - H), (0, self.Wp - W), (0, 0)), mode="edge").astype(np.float32)
        self._work = self.pre_pad.copy()  # the frame before the sensor; painted regions restored after each frame
        self._painted: list = []
        occ = camera.occlusion
        self.bubble_rgb = (None if occ is None else
                           np.ascontiguousarray(self.G * np.float32(occ.intensity) + self.O, dtype=np.float32))
        self._xc32 = camera._xc.astype(np.float32)
        grow = 0 if occ is None else int(math.ceil(2 * (occ.radius_px * (1 + occ.radius_jitter) * (1 + occ.wobble)
                                                      + 1.0 / s) * s)) + 4
        self._xe = (np.arange(W + grow) + 0.5).astype(np.float32) / np.float32(s)
        self._ye = (np.arange(H + grow) + 0.5).astype(np.float32) / np.float32(s)
        self._yc32 = camera._yc.astype(np.float32)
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
                u = jpeg_codec(self.quality)(u)
            pool[m] = u.reshape(self.nbh, 8, self.Wp, 3)
        self.pool = pool
        if M > 1:
            self.rtab = np.random.default_rng([self.seed & 0xFFFFFFFF, _STREAM_BLOCKS]).integers(
                0, M, _RT_LEN + self.nbh).astype(np.intp)
            self.band_ids = np.arange(self.nbh, dtype=np.intp)
            # the same gather as pool[rtab[o:o + nbh], band_ids], as one take over (realisation, band) rows
            self._pool_bands = self.pool.reshape(M * self.nbh, 8 * self.Wp * 3)
            self._rtab_rows = self.rtab * self.nbh
        if self.noise_ab is not None:
            self.z_len = max(_Z_LEN, 4 * self.nb * 192)
            self.ztab = np.random.default_rng([self.seed & 0xFFFFFFFF, _STREAM_Z]).standard_normal(
                self.z_len + self.Hp * self.Wp * 3, dtype=np.float32)
        self._templates = None
        self._templates_cut = None
        self._clamp_cache: dict = {}
        self._arange = np.arange(0, dtype=np.intp)
        self._dirty = np.zeros((self.nbh, self.nbw), bool)
        # the work buffer as (8 rows, block row, block column, 8 columns, 3): a gather over
        # (block row, block column) gives the blocks side by side, the layout the JPEG codec takes
        self._work_t = self._work.reshape(self.nbh, 8, self.nbw, 8, 3).transpose(1, 0, 2, 3, 4)
        self._pre_t = self.pre_pad.reshape(self.nbh, 8, self.nbw, 8, 3).transpose(1, 0, 2, 3, 4)
        self._arena = None  # the batch path's work slots (_slots)
        # channel-first copies for the robot's compositing (_paint_weights); G broadcast over channels
        self._scene_cf = np.ascontiguousarray(self.scene.transpose(2, 0, 1))
        self._G_cf = np.ascontiguousarray(self.G.transpose(2, 0, 1)) if self.G.shape[2] == 3 else self.G[..., 0][None]
        self._O_cf = np.ascontiguousarray(self.O.transpose(2, 0, 1))
        self._cut_index: dict = {}
        self._seed_mix = _splitmix(self.seed & _M64)
        self._jpeg = jpeg_codec(self.quality) if self.quality is not None else None
        # the camera's sprite colours (outline, hull, deck): read from it, so this module needs no render import
        self._sprite_rgb = np.stack(camera.SPRITE_RGB, axis=1).astype(np.float32)  # (3 ch, 3 layers)

    # ------------------------------------------------------------------ helpers
    def _blur(self, img: np.ndarray) -> np.ndarray:
        if self.kernel is None:
            return img
        return self.kernel.apply_nearest(img)

    def _noisy(self, f: np.ndarray, z: np.ndarray) -> np.ndarray:
        return _noisy_ab(f, z, self.noise_ab)

    @staticmethod
    def _quantise(f: np.ndarray) -> np.ndarray:
        g = np.maximum(f, np.float32(0))
        np.minimum(g, np.float32(255), out=g)
        g += np.float32(0.5)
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
        K = int(min(_MAX_STREAK_SAMPLES, max(2, math.ceil(length / _STREAK_SPACING) + 1)))
        u = (np.arange(K) + 0.5) / K - 0.5
        return p[None, :] + u[:, None] * streak[None, :]

    def path_samples(self, path: np.ndarray) -> np.ndarray:
        """A path (K, 2) taken at equal time steps over the exposure, resampled (linear
        interpolation) at the midpoints of equal time slices, as :meth:`exposure_samples`."""
        tk = np.linspace(0.0, 1.0, len(path))
        length = float(np.hypot(*np.diff(path, axis=0).T).sum()) * self.cam.scale if len(path) > 1 else 0.0
        k = int(min(_MAX_STREAK_SAMPLES, max(2, math.ceil(length / _STREAK_SPACING) + 1)))
        u = (np.arange(k) + 0.5) / k
        return np.stack([np.interp(u, tk, path[:, 0]), np.interp(u, tk, path[:, 1])], axis=1)

    def _sprite_weights(self, xs: np.ndarray, ys: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Compositing weights (K, 4, h, w) (background, outline, hull, deck) of the sprite centred at
        (px[k], py[k]) (map px) on the pixel-centre grid xs (w,), ys (h,) (map px), float32."""
        f32 = np.float32
        s = self.cam.scale
        g = self.cam.sprite
        K = len(px)
        dx = (xs.astype(f32) - px.astype(f32)[:, None])[:, None, :]  # (K, 1, w)
        dy = (ys.astype(f32) - py.astype(f32)[:, None])[:, :, None]  # (K, h, 1)
        dy2 = dy * dy
        ex = np.abs(dx)
        ex -= f32(g.half_len)
        np.maximum(ex, 0, out=ex)
        ex *= ex
        d_seg = ex + dy2  # squared distance to the hull's spine (K, h, w)
        np.sqrt(d_seg, out=d_seg)
        d_c = dx * dx + dy2
        np.sqrt(d_c, out=d_c)
        wts = np.empty((K, 4, len(ys), len(xs)), f32)
        w_b, a_out, a_hull, a_deck = wts[:, 0], wts[:, 1], wts[:, 2], wts[:, 3]
        for dst, dist, c in ((a_out, d_seg, 0.5 + (g.beam_radius + g.outline) * s),
                             (a_hull, d_seg, 0.5 + g.beam_radius * s), (a_deck, d_c, 0.5 + g.deck_radius * s)):
            np.multiply(dist, f32(-s), out=dst)
            dst += f32(c)
            np.maximum(dst, 0, out=dst)
            np.minimum(dst, 1, out=dst)
        # layered compositing, expanded: c = base*(1-ao)(1-ah)(1-ad) + O*ao(1-ah)(1-ad) + H*ah(1-ad) + D*ad,
        # averaged over the exposure samples (weights per pixel, colours per channel)
        np.subtract(1, a_deck, out=w_b)  # 1 - ad
        a_hull *= w_b  # w_h = ah (1 - ad)
        w_b -= a_hull  # (1 - ah)(1 - ad)
        a_out *= w_b  # w_o
        w_b -= a_out  # w_b
        return wts

    def _streak_templates(self):
        """The sprite's weights at Q x Q sub-pixel phases (1/Q render px), for the motion-blur
        samples: (Q, Q, 4, 2R+1, 2R+1), pixel (jy + r - R, jx + c - R) for a sample at render
        position (jx + (qx + 0.5)/Q, jy + (qy + 0.5)/Q)."""
        if self._templates is None:
            s = self.cam.scale
            R = int(math.ceil(self.cam._reach * s)) + 1
            q = (np.arange(_PHASES) + 0.5) / _PHASES  # sample offsets within the pixel (render px)
            grid = (np.arange(-R, R + 1) + 0.5) / s  # pixel centres relative to the pixel's origin (map px)
            w = self._sprite_weights(grid, grid, np.repeat(q / s, _PHASES), np.tile(q / s, _PHASES))
            w[:, 0] -= 1.0  # background weight minus 1: it is 1 wherever a sample's template does not reach
            # sample k = (qx, qy) = (k // Q, k % Q)
            self._templates = (np.ascontiguousarray(w.reshape(_PHASES, _PHASES, 4, 2 * R + 1, 2 * R + 1)
                                                    .transpose(1, 0, 2, 3, 4)), R)
        return self._templates

    def _cropped_templates(self):
        """The templates cut to the rows and columns where any phase is non-zero (adding the rest
        adds exact zeros): a list indexed by qy * Q + qx of (4, h, w) arrays, and the cut (r0, c0)."""
        if self._templates_cut is None:
            T, R = self._streak_templates()
            nz = np.abs(T).max(axis=(0, 1, 2)) > 0
            rows, cols = np.flatnonzero(nz.any(axis=1)), np.flatnonzero(nz.any(axis=0))
            r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            cut = [np.ascontiguousarray(T[qy, qx, :, r0:r1, c0:c1]) for qy in range(_PHASES) for qx in range(_PHASES)]
            self._templates_cut = (cut, r0, c0, r1 - r0, c1 - c0)
            self._cut_stack = np.stack(cut).reshape(len(cut), -1)  # (phases, 4 h w): the batch's gather
        return self._templates_cut

    def quantised_samples(self, pts: np.ndarray) -> np.ndarray:
        """Where the motion-blur samples are drawn: ``pts`` rounded to the 1/Q-render-pixel phase
        grid (at most 1/(2 Q scale) map px away); a single sample is drawn exactly."""
        if len(pts) == 1:
            return pts
        s = self.cam.scale
        X = np.asarray(pts, dtype=np.float64) * s
        return (np.floor(X) + (np.floor((X - np.floor(X)) * _PHASES) + 0.5) / _PHASES) / s

    def _sample_list(self, x: float, y: float, vx: float, vy: float) -> list:
        """:meth:`exposure_samples` as a list of (x, y) Python floats (the same arithmetic, no arrays)."""
        T = self.model.motion_blur.exposure_s
        if T <= 0:
            return [(x, y)]
        sx, sy = vx * T, vy * T
        length = float(np.hypot(sx, sy)) * self.cam.scale
        if length == 0:
            return [(x, y)]
        K = int(min(_MAX_STREAK_SAMPLES, max(2, math.ceil(length / _STREAK_SPACING) + 1)))
        out = []
        for k in range(K):
            u = (k + 0.5) / K - 0.5
            out.append((x + u * sx, y + u * sy))
        return out

    def _robot_weights(self, pts: list, i0: int, i1: int, j0: int, j1: int) -> np.ndarray:
        """The sprite's compositing weights (4, i1 - i0, j1 - j0) on the patch, averaged over the
        exposure samples ``pts`` (map px); layer 0 is the background's weight."""
        K = len(pts)
        if K == 1:  # exact sub-pixel sprite
            return self._sprite_weights(self._xc32[j0:j1], self._yc32[i0:i1], np.array([pts[0][0]]),
                                        np.array([pts[0][1]]))[0]
        # the exposure samples from the phase templates, accumulated on the unclipped extent
        s = self.cam.scale
        cut, r0, c0, th, tw = self._cropped_templates()
        R = self._templates[1]
        cells = []
        for x, y in pts:
            x, y = x * s, y * s
            jx, jy = math.floor(x), math.floor(y)
            cells.append((jx, jy, min(int((y - jy) * _PHASES), _PHASES - 1) * _PHASES
                          + min(int((x - jx) * _PHASES), _PHASES - 1)))
        bmin = min(c[0] for c in cells)
        amin = min(c[1] for c in cells)
        acc = np.zeros((4, max(c[1] for c in cells) - amin + 2 * R + 1, max(c[0] for c in cells) - bmin + 2 * R + 1),
                       np.float32)
        acc[0] = K
        for jx, jy, q in cells:  # template origin (pixel jy - R) in the accumulator, cut at (r0, c0)
            a, b = jy - amin + r0, jx - bmin + c0
            v = acc[:, a:a + th, b:b + tw]
            np.add(v, cut[q], out=v)
        # the patch [i0, i1) x [j0, j1) inside the accumulator (which covers it: reach + 1 px)
        a0, b0 = amin - R, bmin - R
        m = acc[:, i0 - a0:i1 - a0, j0 - b0:j1 - b0]
        m *= np.float32(1.0 / K)
        return m

    def _patch_bounds(self, pts: list):
        s = self.cam.scale
        r = self.cam._reach
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        j0 = max(0, int(math.floor((min(xs) - r) * s)))
        j1 = min(self.W, int(math.ceil((max(xs) + r) * s)) + 1)
        i0 = max(0, int(math.floor((min(ys) - r) * s)))
        i1 = min(self.H, int(math.ceil((max(ys) + r) * s)) + 1)
        return i0, i1, j0, j1

    def _paint_robot(self, F: np.ndarray, pts):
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
        return self._paint_weights(F, self._robot_weights(pts, i0, i1, j0, j1), i0, i1, j0, j1)

    def _paint_weights(self, F: np.ndarray, m: np.ndarray, i0: int, i1: int, j0: int, j1: int):
        """:meth:`_paint_robot` from the sprite's weights ``m`` (4, i1 - i0, j1 - j0) on the patch."""
        # composited channel-first (3, h, w): the same float32 operations per element as in (h, w, 3),
        # without numpy's slow broadcasts over a trailing axis of 3 and the transposed copy of the
        # sprite's colour product
        h, w = m.shape[1], m.shape[2]
        patch = self._scene_cf[:, i0:i1, j0:j1] * m[0]
        patch += (self._sprite_rgb @ m[1:].reshape(3, h * w)).reshape(3, h, w)
        if not self.identity_affine:
            patch *= self._G_cf[:, i0:i1, j0:j1]
            patch += self._O_cf[:, i0:i1, j0:j1]
        patch = patch.transpose(1, 2, 0)
        kr = self.kr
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

    def _replicate_edges(self, win: np.ndarray, wi0: int, wi1: int, wj0: int, wj1: int, ci0: int, cj0: int):
        """The window [wi0, wi1) x [wj0, wj1) from its part inside the image (``win``, origin (ci0,
        cj0)), the rows and columns beyond the image copied from the edge ('nearest')."""
        return win.take(self._clamped(wi0, wi1, self.H, ci0), axis=0).take(self._clamped(wj0, wj1, self.W, cj0), axis=1)

    def _clamped(self, a0: int, a1: int, n: int, c0: int) -> np.ndarray:
        """Indices a0..a1-1 clamped to [0, n), minus c0 (a window's edge replication; cached)."""
        key = (a0, a1, n, c0)
        ix = self._clamp_cache.get(key)
        if ix is None:
            if len(self._clamp_cache) > 4096:
                self._clamp_cache.clear()
            ix = self._clamp_cache[key] = np.clip(np.arange(a0, a1), 0, n - 1) - c0
        return ix

    # ------------------------------------------------------------------ frame
    def _bubbles(self, F: np.ndarray, bubbles) -> list:
        """Composite the bubbles onto F; their alphas are computed in one batch over boxes of a
        common size. Returns the boxes (i0, i1, j0, j1) they changed."""
        boxes = self._bubble_boxes(bubbles)
        if not boxes:
            return []
        a = self._bubble_alphas(boxes)
        rects = []
        for k, (i0, i1, j0, j1, _) in enumerate(boxes):
            f = F[i0:i1, j0:j1]
            t = self.bubble_rgb[i0:i1, j0:j1] - f
            t *= a[k, :i1 - i0, :j1 - j0]
            f += t
            rects.append((i0, i1, j0, j1))
        return rects

    def _bubble_boxes(self, bubbles) -> list:
        """The bubbles' boxes (i0, i1, j0, j1, bubble) on the frame (those inside it)."""
        s = self.cam.scale
        W, H = self.W, self.H
        boxes = []
        for b in bubbles:
            r = b.radius + 1.0 / s
            j0 = max(0, int(math.floor((b.x - r) * s)))
            j1 = min(W, int(math.ceil((b.x + r) * s)) + 1)
            i0 = max(0, int(math.floor((b.y - r) * s)))
            i1 = min(H, int(math.ceil((b.y + r) * s)) + 1)
            if j0 < j1 and i0 < i1:
                boxes.append((i0, i1, j0, j1, b))
        return boxes

    def _bubble_alphas(self, boxes: list) -> np.ndarray:
        """The alphas (n, hm, wm, 3) float32 of the boxes over their common size (hm, wm), repeated
        over the 3 channels (an elementwise function of each pixel's coordinates: the same values for
        any batch of boxes, and those of the frozen :meth:`_bubbles` of tests/world/reference_pipeline.py)."""
        s = self.cam.scale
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
        # the same numbers once per colour channel: the compositing then multiplies without a
        # broadcast over the channels (which numpy runs ~3x slower)
        a = np.empty(d.shape + (3,), np.float32)
        a[..., 0] = d
        a[..., 1] = d
        a[..., 2] = d
        return a

    def _box_coordinates(self, boxes: list, hm: int, wm: int):
        """Pixel-centre coordinates (map px, float32) of each box's columns (n, wm) and rows (n, hm)
        from its origin on (boxes near the edge are shorter: their coordinates run on beyond the image)."""
        ar = self._arange
        if len(ar) < max(hm, wm):
            ar = self._arange = np.arange(max(hm, wm), dtype=np.intp)
        org = np.array([(j0, i0) for i0, _, j0, _, _ in boxes], np.intp)
        return self._xe[org[:, :1] + ar[:wm]], self._ye[org[:, 1:] + ar[:hm]]

    def pre_noise(self, pts, frame_index: int):
        """The frame before the sensor, padded (Hp, Wp, 3) float32 (a work buffer, valid until the
        next call), and the block-aligned rectangles (i0, i1, j0, j1) where it differs from the
        static layer's. ``pts``: the exposure samples ((K, 2) array or list of (x, y), map px) or None."""
        F = self._work
        for i0, i1, j0, j1 in self._painted:
            F[i0:i1, j0:j1] = self.pre_pad[i0:i1, j0:j1]
        painted = self._painted = []
        if pts is not None:
            rect = self._paint_robot(F, pts)
            if rect is not None:
                painted.append(rect)
        if self.bubble_rgb is not None:
            painted += self._bubbles(F, self.cam.bubbles(frame_index))
        # the 8 x 8 blocks they touch
        return F, [(i0 // 8 * 8, -(-i1 // 8) * 8, j0 // 8 * 8, -(-j1 // 8) * 8) for i0, i1, j0, j1 in painted]

    def _frame_hashes(self, frame_index: int) -> tuple[int, int]:
        """(frame_hash(seed, k, 1), frame_hash(seed, k, 2)), sharing the first two mixing rounds."""
        h = _splitmix(self._seed_mix ^ (int(frame_index) & _M64))
        return _splitmix(h ^ 1), _splitmix(h ^ 2)

    def _dirty_blocks(self, rects: list):
        """(bi, bj): the 8 x 8 blocks covered by the block-aligned rectangles, in row-major order."""
        dirty = self._dirty
        dirty[:] = False
        for i0, i1, j0, j1 in rects:
            dirty[i0 // 8:i1 // 8, j0 // 8:j1 // 8] = True
        return np.nonzero(dirty)

    def render_at(self, x: float, y: float, velocity, frame_index: int) -> np.ndarray:
        """The frame with the robot's mid-exposure position (x, y) and velocity (map px/s):
        ``render(exposure_samples((x, y), velocity), frame_index)`` without the arrays."""
        return self.render(self._sample_list(x, y, float(velocity[0]), float(velocity[1])), frame_index)

    def render(self, pts, frame_index: int) -> np.ndarray:
        F, rects = self.pre_noise(pts, frame_index)
        h1, h2 = self._frame_hashes(frame_index)
        # background: each 8-row band of the frame from one of the M precomputed realisations
        if self.M > 1:
            o1 = h1 % _RT_LEN
            rows = self._rtab_rows[o1:o1 + self.nbh] + self.band_ids
            out = self._pool_bands.take(rows, axis=0).reshape(self.Hp, self.Wp, 3)
        else:
            out = self.pool[0].reshape(self.Hp, self.Wp, 3).copy()
        if len(rects) == 1 and self.quality is None:  # one rectangle: process it in place
            i0, i1, j0, j1 = rects[0]
            f = F[i0:i1, j0:j1]
            if self.noise_ab is not None:
                o2 = h2 % self.z_len
                f = self._noisy(f, self.ztab[o2:o2 + f.size].reshape(f.shape))
            out[i0:i1, j0:j1] = self._quantise(f)
        elif rects:  # gather the dirty 8 x 8 blocks, noise, quantise (and JPEG) them together
            bi, bj = self._dirty_blocks(rects)
            n = len(bi)
            # blocks side by side: (8 rows, n blocks, 8 columns, 3), in the block order (bi, bj)
            f = self._work_t[:, bi, bj]
            if self.noise_ab is not None:
                o2 = h2 % self.z_len
                z = self.ztab[o2:o2 + f.size].reshape(n, 8, 8, 3).transpose(1, 0, 2, 3)
                f = self._noisy(f, z)
            np.clip(f, 0, 255, out=f)
            f += np.float32(0.5)
            u = f.astype(np.uint8)  # _quantise
            if self.quality is not None:
                u = self._jpeg(u.reshape(8, n * 8, 3)).reshape(8, n, 8, 3)
            out.reshape(self.nbh, 8, self.nbw, 8, 3).transpose(1, 0, 2, 3, 4)[:, bi, bj] = u
        img = out
        if self.Hp != self.H or self.Wp != self.W:
            img = np.ascontiguousarray(img[:self.H, :self.W])
        return img

    # ------------------------------------------------------------------ batches
    def render_many(self, items) -> np.ndarray:
        """The frames of ``items``, a sequence of (pts, frame_index) as :meth:`render` takes them,
        as one (N, H, W, 3) uint8 array: the same pixels as ``[render(pts, k) for pts, k in items]``
        (tested byte for byte), the per-frame fixed costs paid once per chunk of up to
        :attr:`batch_chunk` frames (:meth:`_batch_paint`, :func:`_sensor_stage`)."""
        items = list(items)
        out = np.empty((len(items), self.Hp, self.Wp, 3), np.uint8)
        for c0 in range(0, len(items), self.batch_chunk):
            _sensor_stage([self._batch_paint(items[c0:c0 + self.batch_chunk], out[c0:c0 + self.batch_chunk])])
        if self.Hp != self.H or self.Wp != self.W:
            out = np.ascontiguousarray(out[:, :self.H, :self.W])
        return out

    batch_chunk = 16  # frames a batch works on at once (each needs a pre-sensor frame buffer: Hp x Wp x 3 float32)

    def _slots(self, n: int) -> np.ndarray:
        """Work buffers for n frames (n, Hp, Wp, 3) float32, each the padded pre-sensor frame (equal to
        ``pre_pad`` outside what a batch paints; restored block by block after it)."""
        a = self._arena
        if a is None or len(a) < n:
            a = np.empty((n, self.Hp, self.Wp, 3), np.float32)
            a[:] = self.pre_pad
            self._arena = a
        return a[:n]

    def _batch_paint(self, items: list, out: np.ndarray) -> tuple:
        """A chunk's frames up to the sensor: the robots and bubbles painted in the work slots, the
        dirty 8 x 8 blocks gathered (then the slots restored), ``out`` (n, Hp, Wp, 3) filled with the
        background pool's bands. Returns (self, out, f, zparts, bm, bi, bj): f the (8, G, 8, 3)
        float32 dirty blocks (block g of frame bm[g] at block (bi[g], bj[g])) or None when there are
        none, zparts the noise of each frame's blocks as render() draws it ((g, 8, 8, 3) views of the
        noise table, in block order) or None without sensor noise."""
        n = len(items)
        if n == 1:
            return self._single_paint(items[0], out)
        nbh, nbw = self.nbh, self.nbw
        slots = self._slots(n)
        try:
            rects_per = []
            boxes: list = []  # (frame, box), each frame's bubbles in order
            hashes = []
            robot = self._batch_robot(slots, items)
            for m, (pts, k) in enumerate(items):
                k = int(k)
                hashes.append(self._frame_hashes(k))
                rects = [] if robot[m] is None else [robot[m]]
                if self.bubble_rgb is not None:
                    for box in self._bubble_boxes(self.cam.bubbles(k)):
                        boxes.append((m, box))
                        rects.append(box[:4])
                rects_per.append(rects)
            if boxes:
                self._batch_bubbles(slots, boxes)
            dirty = np.zeros((n, nbh, nbw), bool)
            rect_mode = {}  # frames whose one rectangle render() noises in place (row-major noise)
            for m, rects in enumerate(rects_per):
                for i0, i1, j0, j1 in rects:
                    dirty[m, i0 // 8:-(-i1 // 8), j0 // 8:-(-j1 // 8)] = True
                if len(rects) == 1 and self.quality is None:
                    j0, j1 = rects[0][2:]
                    rect_mode[m] = -(-j1 // 8) - j0 // 8  # its width in blocks
            bm, bi, bj = np.nonzero(dirty)
            f = None
            if len(bm):  # (8, G, 8, 3): row r of block (m, bi, bj) is the 24 floats of slot row 8 bi + r at 8 bj
                ri = ((bm * self.Hp + bi * 8)[None, :] + _AR8) * nbw + bj[None, :]
                f = slots.reshape(-1, 24).take(ri, axis=0).reshape(8, len(bm), 8, 3)
            pre = self.pre_pad
            for m, rects in enumerate(rects_per):  # the slots restored where painted
                sl = slots[m]
                for i0, i1, j0, j1 in rects:
                    sl[i0:i1, j0:j1] = pre[i0:i1, j0:j1]
        except BaseException:
            self._arena = None  # a half-painted chunk: rebuild the slots next time
            raise
        # the background: each frame's 8-row bands from the pool, all frames in one take
        if self.M > 1:
            o1 = np.array([h1 % _RT_LEN for h1, _ in hashes], np.intp)
            rows = self._rtab_rows[o1[:, None] + self.band_ids] + self.band_ids
            self._pool_bands.take(rows.reshape(-1), axis=0, out=out.reshape(n * nbh, -1))
        else:
            out[:] = self.pool[0].reshape(self.Hp, self.Wp, 3)
        zparts = None
        if f is not None and self.noise_ab is not None:
            # render()'s noise: block b of a frame takes ztab[o2 + 192 b:] (rows 24 apart); a frame noised
            # in place (one rectangle, no JPEG) takes it row-major over its rectangle
            zt = self.ztab
            zparts = []
            for m, c in enumerate(dirty.sum(axis=(1, 2)).tolist()):
                if not c:
                    continue
                o2 = hashes[m][1] % self.z_len
                z = zt[o2:o2 + c * 192]
                wb = rect_mode.get(m)
                if wb is None:
                    zparts.append(z.reshape(c, 8, 8, 3))
                else:  # (hb 8, wb 8, 3) row-major, to blocks in (bi, bj) order
                    zparts.append(z.reshape(c // wb, 8, wb, 8, 3).transpose(0, 2, 1, 3, 4).reshape(c, 8, 8, 3))
        return (self, out, f, zparts, bm, bi, bj)

    def _single_paint(self, item, out: np.ndarray) -> tuple:
        """:meth:`_batch_paint` of one frame, painted as :meth:`render` paints it (:meth:`pre_noise`,
        its work buffer restored lazily at the next frame)."""
        pts, k = item
        k = int(k)
        F, rects = self.pre_noise(pts, k)
        h1, h2 = self._frame_hashes(k)
        if self.M > 1:
            o1 = h1 % _RT_LEN
            self._pool_bands.take(self._rtab_rows[o1:o1 + self.nbh] + self.band_ids, axis=0,
                                  out=out.reshape(self.nbh, -1))
        else:
            out[0] = self.pool[0].reshape(self.Hp, self.Wp, 3)
        if not rects:
            return (self, out, None, None, (), (), ())
        bi, bj = self._dirty_blocks(rects)
        c = len(bi)
        f = self._work_t[:, bi, bj]
        zparts = None
        if self.noise_ab is not None:
            o2 = h2 % self.z_len
            z = self.ztab[o2:o2 + c * 192]
            if len(rects) == 1 and self.quality is None:  # noised in place by render(): row-major over the rectangle
                wb = (rects[0][3] - rects[0][2]) // 8
                zparts = [z.reshape(c // wb, 8, wb, 8, 3).transpose(0, 2, 1, 3, 4).reshape(c, 8, 8, 3)]
            else:
                zparts = [z.reshape(c, 8, 8, 3)]
        return (self, out, f, zparts, np.zeros(c, np.intp), bi, bj)

    _BATCH_MAX_K = 16  # motion-blur samples up to which a batch accumulates a frame's weights with the others'
    _BATCH_MAX_AREA = 1600  # and accumulator area (render px)

    def _batch_robot(self, slots: np.ndarray, items: list) -> list:
        """Paint each item's robot into its slot as :meth:`_paint_robot` does; returns each frame's
        changed rectangle or None. The frames with 2..16 exposure samples get their weights from
        :meth:`_batch_weights` (all at once), the others (one sample, long streaks) frame by frame."""
        rects: list = [None] * len(items)
        sel = []
        for m, (pts, _) in enumerate(items):
            if pts is None:
                continue
            if isinstance(pts, np.ndarray):
                pts = [tuple(p) for p in pts.tolist()]
            if 2 <= len(pts) <= self._BATCH_MAX_K:
                sel.append((m, pts))
            else:
                rects[m] = self._paint_robot(slots[m], pts)
        if len(sel) == 1:  # nothing to share
            rects[sel[0][0]] = self._paint_robot(slots[sel[0][0]], sel[0][1])
        elif sel:
            for m, pts, w, b in self._batch_weights(sel):
                rects[m] = None if w is None else self._paint_weights(slots[m], w, *b)
        return rects

    def _batch_weights(self, sel: list) -> list:
        """:meth:`_patch_bounds` and :meth:`_robot_weights` of several frames at once, ``sel`` a list
        of (slot, pts) with 2..16 samples each: the same float64 cell arithmetic (vectorised), and the
        same float32 sums in the same order (the background layer starts at K, the samples' templates
        are added in turn, then the patch is scaled by 1/K) as one sequential ``add.reduce`` over a
        stack (frame, K + 1, 4, h, w) holding each sample's cut template at its place and zeros
        elsewhere (adding 0 changes no value; numpy reduces a non-innermost axis in order). Returns
        (slot, pts, weights (4, i1 - i0, j1 - j0) or None when the patch is empty, (i0, i1, j0, j1));
        frames whose accumulator would exceed 1,600 px are done by :meth:`_robot_weights`."""
        s = self.cam.scale
        reach = self.cam._reach
        cut, r0, c0, th, tw = self._cropped_templates()
        R = self._templates[1]
        Ks = [len(p) for _, p in sel]
        P = np.array([xy for _, p in sel for xy in p], np.float64)  # (sum K, 2) map px
        starts = np.cumsum([0] + Ks[:-1])
        lo = np.minimum.reduceat(P, starts, axis=0)
        hi = np.maximum.reduceat(P, starts, axis=0)
        # _patch_bounds
        j0 = np.maximum(np.floor((lo[:, 0] - reach) * s), 0).astype(np.intp).tolist()
        j1 = np.minimum(np.ceil((hi[:, 0] + reach) * s) + 1, self.W).astype(np.intp).tolist()
        i0 = np.maximum(np.floor((lo[:, 1] - reach) * s), 0).astype(np.intp).tolist()
        i1 = np.minimum(np.ceil((hi[:, 1] + reach) * s) + 1, self.H).astype(np.intp).tolist()
        # the samples' template cells (_robot_weights)
        X = P * s
        J = np.floor(X)
        Q = np.minimum(((X - J) * _PHASES).astype(np.intp), _PHASES - 1)
        J = J.astype(np.intp)
        q = Q[:, 1] * _PHASES + Q[:, 0]
        bmin, amin = np.minimum.reduceat(J, starts, axis=0).T
        bmax, amax = np.maximum.reduceat(J, starts, axis=0).T
        ha = amax - amin + 2 * R + 1
        wa = bmax - bmin + 2 * R + 1
        ok = (ha * wa <= self._BATCH_MAX_AREA).tolist()
        out = []
        keep = []
        for t, (m, pts) in enumerate(sel):
            b = (i0[t], i1[t], j0[t], j1[t])
            if b[0] >= b[1] or b[2] >= b[3]:
                out.append((m, pts, None, b))
            elif not ok[t]:
                out.append((m, pts, self._robot_weights(pts, *b), b))
            else:
                keep.append(t)
        if not keep:
            return out
        if len(keep) < len(sel):
            idx = np.concatenate([np.arange(starts[t], starts[t] + Ks[t]) for t in keep])
            J, q = J[idx], q[idx]
            amin, bmin, ha, wa = amin[keep], bmin[keep], ha[keep], wa[keep]
        Kk = np.array([Ks[t] for t in keep], np.intp)
        n = len(keep)
        Ha, Wa, Kx = int(ha.max()), int(wa.max()), int(Kk.max())
        plane = 4 * Ha * Wa
        frame = np.repeat(np.arange(n), Kk)
        k = np.arange(len(frame)) - np.repeat(np.cumsum(Kk) - Kk, Kk)
        offs = (frame * (Kx + 1) + k + 1) * plane + (J[:, 1] - amin[frame] + r0) * Wa + J[:, 0] - bmin[frame] + c0
        idx0 = self._cut_index.get((Ha, Wa))
        if idx0 is None:
            if len(self._cut_index) > 256:
                self._cut_index.clear()
            L, rr, cc = np.meshgrid(np.arange(4), np.arange(th), np.arange(tw), indexing="ij")
            idx0 = self._cut_index[(Ha, Wa)] = (L * (Ha * Wa) + rr * Wa + cc).reshape(-1)
        S = np.zeros((n, Kx + 1, 4, Ha, Wa), np.float32)
        S[:, 0, 0] = Kk.astype(np.float32)[:, None, None]
        S.reshape(-1)[offs[:, None] + idx0] = self._cut_stack[q]
        acc = np.add.reduce(S, axis=1)  # (n, 4, Ha, Wa)
        acc *= (1.0 / Kk).astype(np.float32)[:, None, None, None]
        a0 = (amin - R).tolist()
        b0 = (bmin - R).tolist()
        for u, t in enumerate(keep):
            m, pts = sel[t]
            out.append((m, pts, acc[u, :, i0[t] - a0[u]:i1[t] - a0[u], j0[t] - b0[u]:j1[t] - b0[u]],
                        (i0[t], i1[t], j0[t], j1[t])))
        return out

    def _batch_bubbles(self, slots: np.ndarray, boxes: list) -> None:
        """Composite the batch's bubbles, ``boxes`` a list of (frame, box) in each frame's bubble
        order, into the work slots: the alphas of all boxes in one batch (:meth:`_bubble_alphas`),
        then each box as :meth:`_bubbles` composites it."""
        a = self._bubble_alphas([box for _, box in boxes])
        rgb = self.bubble_rgb
        for k, (m, (i0, i1, j0, j1, _)) in enumerate(boxes):
            f = slots[m, i0:i1, j0:j1]
            t = rgb[i0:i1, j0:j1] - f
            t *= a[k, :i1 - i0, :j1 - j0]
            f += t

_AR8 = np.arange(8, dtype=np.intp)[:, None]
_JPEG_MAX_BLOCKS = 4096  # blocks side by side in one JPEG image (32,768 px wide; libjpeg allows 65,500)


def _jpeg_packed(codec: JpegCodec, u: np.ndarray) -> np.ndarray:
    """JPEG round trip of (8, G, 8, 3) uint8 blocks side by side (in images of at most 4,096 blocks)."""
    G = u.shape[1]
    if G <= _JPEG_MAX_BLOCKS:
        return codec(u.reshape(8, G * 8, 3)).reshape(8, G, 8, 3)
    return np.concatenate([_jpeg_packed(codec, np.ascontiguousarray(u[:, g:g + _JPEG_MAX_BLOCKS]))
                           for g in range(0, G, _JPEG_MAX_BLOCKS)], axis=1)


def _noisy_ab(f: np.ndarray, z: np.ndarray, ab) -> np.ndarray:
    """f + sqrt(A max(f, 0) + B) z in float32, (A, B) = ``ab`` (:meth:`DegradedRenderer._noisy`)."""
    a, b = ab
    sd = np.maximum(f, np.float32(0))
    sd *= np.float32(a)
    sd += np.float32(b)
    np.sqrt(sd, out=sd)
    sd *= z
    sd += f
    return sd


def _sensor_stage(parts: list) -> None:
    """The sensor and JPEG for painted chunks (:meth:`DegradedRenderer._batch_paint`), possibly of
    several renderers: each chunk's dirty blocks noised and quantised together (elementwise: the
    values of render()), then the blocks of all chunks with the same JPEG quality through one JPEG
    round trip (with 4:4:4 chroma JPEG blocks are independent: the pixels of compressing each frame
    alone), then scattered into each chunk's frames."""
    by_q: dict = {}
    for p in parts:
        pipe, out, f, zparts = p[:4]
        if f is None:
            continue
        if zparts is not None:
            z = zparts[0] if len(zparts) == 1 else np.concatenate(zparts)
            f = _noisy_ab(f, z.transpose(1, 0, 2, 3), pipe.noise_ab)
        np.clip(f, 0, 255, out=f)
        f += np.float32(0.5)
        by_q.setdefault(pipe.quality, []).append((p, f.astype(np.uint8)))
    for q, pu in by_q.items():
        if q is not None:
            dec = _jpeg_packed(jpeg_codec(q), pu[0][1] if len(pu) == 1 else np.concatenate([u for _, u in pu], axis=1))
            g0 = 0
            for k, (p, u) in enumerate(pu):
                pu[k] = (p, dec[:, g0:g0 + u.shape[1]])
                g0 += u.shape[1]
        for (pipe, out, _, _, bm, bi, bj), u in pu:
            out.reshape(len(out), pipe.nbh, 8, pipe.nbw, 8, 3).transpose(2, 0, 1, 3, 4, 5)[:, bm, bi, bj] = u


def render_requests(pipes_items) -> list:
    """Frames of several cameras in one call: ``pipes_items`` a sequence of (DegradedRenderer,
    pts, frame_index); returns the frames (H, W, 3) uint8 in that order, each the pixels of
    ``pipe.render(pts, frame_index)``. The requests of one renderer are painted as chunks of a batch
    (:meth:`DegradedRenderer._batch_paint`), then the dirty blocks of all renderers with the same
    sensor go through the sensor stage and one JPEG round trip together (:func:`_sensor_stage`)."""
    groups: dict = {}
    for n, (pipe, pts, k) in enumerate(pipes_items):
        groups.setdefault(id(pipe), (pipe, []))[1].append((n, pts, k))
    result: list = [None] * len(pipes_items)
    parts, chunks = [], []
    for pipe, reqs in groups.values():
        for c0 in range(0, len(reqs), pipe.batch_chunk):
            chunk = reqs[c0:c0 + pipe.batch_chunk]
            out = np.empty((len(chunk), pipe.Hp, pipe.Wp, 3), np.uint8)
            parts.append(pipe._batch_paint([(pts, k) for _, pts, k in chunk], out))
            chunks.append(chunk)
    _sensor_stage(parts)
    for (pipe, out, *_), chunk in zip(parts, chunks):
        crop = (pipe.Hp, pipe.Wp) != (pipe.H, pipe.W)
        for m, (n, _, _) in enumerate(chunk):
            result[n] = out[m, :pipe.H, :pipe.W] if crop else out[m]
    return result
