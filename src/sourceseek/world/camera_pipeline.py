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
  ``pool_size`` realisations; each 8-row band of a frame (a row of 8 x 8 blocks) takes one
  realisation, chosen from (seed, frame). The blocks that the robot or a bubble touches are noised afresh (from a seeded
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

Batches (:meth:`DegradedRenderer.render_many`, :func:`render_requests`; sessions 4 and 5): the same frames
(tested byte for byte), rendered in chunks of frames of one or several renderers (:func:`_render_chunk`):
per frame only the robot and the bubbles are painted into a work slot; the motion-blur weights of all the
chunk's frames that share the phase templates, the bubbles' alphas, the gather of the dirty blocks, their
sensor noise and quantisation, one JPEG round trip per quality, the background bands and the scatter are a
few calls per chunk, on reused buffers (:func:`_scratch`). Session 6: a camera's robot windows are composited
together (:meth:`DegradedRenderer._paint_many`), the bubbles in up to four size classes, the per-frame bookkeeping
vectorised (:func:`_piece_boxes`); still byte-identical (a one-grey-level bound would not be looser with JPEG
on: a float change before the codec that flips an 8-bit value moves DCT coefficients, benchmarks/RESULTS.md).
Session 7: the robot windows of several renderers composited together (:func:`_paint_windows`, for
render_frames' one frame per camera), the dirty rows scattered as 24-byte elements (:func:`_put_rows24`), JPEG
images up to 8,187 blocks wide, window views built on their base buffers (:func:`_strided`). Session 10: the
blur's banded matrices cached per side and shared by kernels with equal taps (:meth:`SeparableKernel._matrices`),
the normals multiplied frame by frame without a concatenated copy, the paint sources stacked (:meth:`DegradedRenderer._paint_stack`).

All randomness comes from ``numpy.random.default_rng([seed, stream, ...])`` tables built once and
offsets hashed from (seed, frame index) (splitmix64): a frame is a pure function of
(camera, seed, frame index, robot position, velocity).
"""

from __future__ import annotations

import io
import math
import threading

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


_SM = tuple(np.uint64(c) for c in (0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB, 30, 27, 31, 1, 2))


def _splitmix_np(x: np.ndarray) -> np.ndarray:
    """:func:`_splitmix` of a uint64 array (numpy's uint64 arithmetic wraps modulo 2**64)."""
    c1, c2, c3, s30, s27, s31 = _SM[:6]
    x = x + c1
    x = (x ^ (x >> s30)) * c2
    x = (x ^ (x >> s27)) * c3
    return x ^ (x >> s31)


def _frame_hashes_np(seed_mix: int, frame_indices: list):
    """:meth:`DegradedRenderer._frame_hashes` of many frames: two uint64 arrays."""
    h = _splitmix_np(np.array([k & _M64 for k in frame_indices], np.uint64) ^ np.uint64(seed_mix))
    return _splitmix_np(h ^ _SM[6]), _splitmix_np(h ^ _SM[7])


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
        if d.decode(memoryview(np.ascontiguousarray(img)).cast("B"))[0] >= 0:  # (no bytes copy)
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
        self._taps = None  # (cols, rows) stacked, and their cache key (_band)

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
        """The banded matrices of :meth:`apply_small` for an (h, w) window: (R, 1, h - 2r, h) (the column taps,
        ``cv[t, 0, i, i:i + k] = cols[t]``) and (R, 1, w, w - 2r) (the row taps, ``ch[t, 0, j:j + k, j] = rows[t]``).
        Each depends on one side only: cached per height and per width, shared by every kernel with the same taps
        (session 10: the cameras of a lockstep batch have one kernel each; before, each cached (h, w) pairs itself
        and built them in Python loops, ~0.35 ms a new size)."""
        key = (h, w)
        m = self._cache.get(key)
        if m is None:
            if len(self._cache) > 4096:
                self._cache.clear()
            m = self._cache[key] = (self._band(h, 0), self._band(w, 1))
        return m

    def _band(self, n: int, side: int) -> np.ndarray:
        taps = self._taps
        if taps is None:
            taps = self._taps = (np.stack(self.cols), np.stack(self.rows))
            self._tkey = (taps[0].tobytes(), taps[1].tobytes(), len(self.cols))
        key = (self._tkey, n, side)
        b = _BANDS.get(key)
        if b is None:
            k = 2 * self.r + 1
            R, m = len(self.cols), n - k + 1
            out_ix = np.arange(max(m, 0))[:, None]
            in_ix = out_ix + np.arange(k)[None, :]  # (m, k): output i (or j) reads input i + q
            if side == 0:  # cv[t, i, i + q] = cols[t][q]
                b = np.zeros((R, max(m, 0), n), np.float32)
                b[:, out_ix, in_ix] = taps[0][:, None, :]
            else:  # ch[t, j + q, j] = rows[t][q]
                b = np.zeros((R, n, max(m, 0)), np.float32)
                b[:, in_ix, out_ix] = taps[1][:, None, :]
            b = b[:, None]
            b.flags.writeable = False
            if sum(a.nbytes for a in _BANDS.values()) + b.nbytes > _BANDS_MAX_BYTES:
                _BANDS.clear()
            _BANDS[key] = b
        return b

    def apply_small(self, x: np.ndarray) -> np.ndarray:
        """:meth:`apply` as two batched matrix products (banded matrices cached per window
        size): faster for the small windows of the per-frame robot patch."""
        cv, ch = self._matrices(x.shape[0], x.shape[1])
        t = np.matmul(cv, x.transpose(2, 0, 1)[None])  # (R, 3, h - 2r, w)
        return np.matmul(t, ch).sum(axis=0).transpose(1, 2, 0)  # (h - 2r, w - 2r, 3)

    def apply_small_cf(self, x: np.ndarray) -> np.ndarray:
        """:meth:`apply_small` of a C-contiguous channel-first window (3, h, w), giving (3, h - 2r, w - 2r):
        the same matrix products (for :meth:`apply_small`'s transposed view numpy hands BLAS a contiguous
        copy, the same operands as here, whenever h - 2r >= 2: tested on window shapes up to 71 px for disc
        radii 0.8-4.8 render px, tests/world/test_camera_speed.py), the terms summed in the same order.
        With one output row numpy takes a matrix-vector path for the view: there :meth:`apply_small`
        itself."""
        cv, ch = self._matrices(x.shape[1], x.shape[2])
        if x.shape[1] - 2 * self.r < 2:  # numpy's matrix-vector path for one output row: take apply_small's
            return self.apply_small(np.ascontiguousarray(x.transpose(1, 2, 0))).transpose(2, 0, 1)
        return np.matmul(np.matmul(cv, x[None]), ch).sum(axis=0)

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
        self._tkey = None  # _template_key
        self._clamp_cache: dict = {}
        self._arange = np.arange(0, dtype=np.intp)
        self._dirty = np.zeros((self.nbh, self.nbw), bool)
        # the work buffer as (8 rows, block row, block column, 8 columns, 3): a gather over
        # (block row, block column) gives the blocks side by side, the layout the JPEG codec takes
        self._work_t = self._work.reshape(self.nbh, 8, self.nbw, 8, 3).transpose(1, 0, 2, 3, 4)
        self._pre_t = self.pre_pad.reshape(self.nbh, 8, self.nbw, 8, 3).transpose(1, 0, 2, 3, 4)
        self._arena = None  # the batch path's work slots (_slots)
        self._psrc = None  # _paint_many's padded sources (_paint_sources)
        self._track = None  # the bubbles' BubbleTrack (_bubble_list)
        self._bubble_d = None  # bubble_rgb - pre_pad (_bubble_delta)
        self._bubble_rp = None  # bubble_rgb padded (_bubble_rgb_pad)
        self._win_xy = None  # padded-frame coordinates (_window_coords)
        self._wkey = None  # _window_key
        self._brows = None  # _block_rows
        # channel-first copies for the robot's compositing (_paint_weights); G broadcast over channels
        self._scene_cf = np.ascontiguousarray(self.scene.transpose(2, 0, 1))
        self._G_cf = np.ascontiguousarray(self.G.transpose(2, 0, 1)) if self.G.shape[2] == 3 else self.G[..., 0][None]
        self._O_cf = np.ascontiguousarray(self.O.transpose(2, 0, 1))
        self._scene_aff_cf = np.ascontiguousarray(self.scene_aff.transpose(2, 0, 1))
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
        # frame_hash(seed, frame_index, 3), its first round shared (_seed_mix)
        ang = 2 * math.pi * (_splitmix(_splitmix(self._seed_mix ^ (int(frame_index) & _M64)) ^ 3) / 2.0 ** 64)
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

    def _template_key(self) -> tuple:
        """What the phase templates depend on: the scale, the sprite's reach and its geometry."""
        k = self._tkey
        if k is None:
            g = self.cam.sprite
            k = self._tkey = (self.cam.scale, self.cam._reach, g.half_len, g.beam_radius, g.outline, g.deck_radius)
        return k

    def _streak_templates(self):
        """The sprite's weights at Q x Q sub-pixel phases (1/Q render px), for the motion-blur
        samples: (Q, Q, 4, 2R+1, 2R+1), pixel (jy + r - R, jx + c - R) for a sample at render
        position (jx + (qx + 0.5)/Q, jy + (qy + 0.5)/Q). Shared by all renderers with the same
        :meth:`_template_key` (built once per process)."""
        if self._templates is None:
            key = self._template_key()
            t = _TEMPLATES.get(key)
            if t is None:
                s = self.cam.scale
                R = int(math.ceil(self.cam._reach * s)) + 1
                q = (np.arange(_PHASES) + 0.5) / _PHASES  # sample offsets within the pixel (render px)
                grid = (np.arange(-R, R + 1) + 0.5) / s  # pixel centres relative to the pixel's origin (map px)
                w = self._sprite_weights(grid, grid, np.repeat(q / s, _PHASES), np.tile(q / s, _PHASES))
                w[:, 0] -= 1.0  # background weight minus 1: it is 1 wherever a sample's template does not reach
                # sample k = (qx, qy) = (k // Q, k % Q)
                T = np.ascontiguousarray(w.reshape(_PHASES, _PHASES, 4, 2 * R + 1, 2 * R + 1).transpose(1, 0, 2, 3, 4))
                # cut to the rows and columns where any phase is non-zero (adding the rest adds exact zeros)
                nz = np.abs(T).max(axis=(0, 1, 2)) > 0
                rows, cols = np.flatnonzero(nz.any(axis=1)), np.flatnonzero(nz.any(axis=0))
                r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
                cut = [np.ascontiguousarray(T[qy, qx, :, r0:r1, c0:c1]) for qy in range(_PHASES) for qx in range(_PHASES)]
                stack = np.stack(cut).reshape(len(cut), -1)  # (phases, 4 h w): the batch's gather
                for a in [T, stack] + cut:
                    a.flags.writeable = False  # shared: read only
                t = _TEMPLATES[key] = ((T, R), (cut, r0, c0, r1 - r0, c1 - c0), stack)
            self._templates, self._templates_cut, self._cut_stack = t
        return self._templates

    def _cropped_templates(self):
        """The templates cut to the rows and columns where any phase is non-zero: a list indexed by
        qy * Q + qx of (4, h, w) arrays, and the cut (r0, c0, h, w)."""
        if self._templates_cut is None:
            self._streak_templates()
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
        jxs, jys = [], []
        floor = math.floor
        for x, y in pts:
            x, y = x * s, y * s
            jx, jy = floor(x), floor(y)
            qy, qx = int((y - jy) * _PHASES), int((x - jx) * _PHASES)
            cells.append((jx, jy, (qy if qy < _PHASES else _PHASES - 1) * _PHASES + (qx if qx < _PHASES else _PHASES - 1)))
            jxs.append(jx)
            jys.append(jy)
        bmin, amin = min(jxs), min(jys)
        acc = np.zeros((4, max(jys) - amin + 2 * R + 1, max(jxs) - bmin + 2 * R + 1), np.float32)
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
        # sprite's colour product; with defocus straight into the channel-first window the blur takes
        h, w = m.shape[1], m.shape[2]
        kr = self.kr
        if kr:
            # the blurred frame differs from the blurred static layer within kr of the patch; that
            # output needs the scene within 2 kr (edge-replicated beyond the image, as for the static layer)
            H, W = self.H, self.W
            oi0, oi1, oj0, oj1 = max(0, i0 - kr), min(H, i1 + kr), max(0, j0 - kr), min(W, j1 + kr)
            wi0, wi1, wj0, wj1 = oi0 - kr, oi1 + kr, oj0 - kr, oj1 + kr
            ci0, ci1, cj0, cj1 = max(0, wi0), min(H, wi1), max(0, wj0), min(W, wj1)
            win = self._scene_aff_cf[:, ci0:ci1, cj0:cj1].copy()
            patch = np.multiply(self._scene_cf[:, i0:i1, j0:j1], m[0], out=win[:, i0 - ci0:i1 - ci0, j0 - cj0:j1 - cj0])
        else:
            patch = self._scene_cf[:, i0:i1, j0:j1] * m[0]
        patch += (self._sprite_rgb @ m[1:].reshape(3, h * w)).reshape(3, h, w)
        if not self.identity_affine:
            patch *= self._G_cf[:, i0:i1, j0:j1]
            patch += self._O_cf[:, i0:i1, j0:j1]
        if kr == 0:
            F[i0:i1, j0:j1] = patch.transpose(1, 2, 0)
            return i0, i1, j0, j1
        if (ci0, ci1, cj0, cj1) != (wi0, wi1, wj0, wj1):  # edge replication beyond the image ('nearest')
            win = win.take(self._clamped(wi0, wi1, self.H, ci0), axis=1).take(self._clamped(wj0, wj1, self.W, cj0), axis=2)
        F[oi0:oi1, oj0:oj1] = self.kernel.apply_small_cf(win).transpose(1, 2, 0)
        return oi0, oi1, oj0, oj1

    _PAINT_PAD = 48  # render px below and right of _paint_many's padded sources (grown on need)

    def _paint_sources(self, need: int):
        """(pad, [scene, G, O]): the channel-first scene and affine map edge-replicated by 2 kr rows and columns
        at the top and left and by ``pad`` >= ``need`` at the bottom and right (:meth:`_paint_many`'s windows:
        element [c, i + 2 kr, j + 2 kr] is the image's [c, clamp(i), clamp(j)])."""
        return self._paint_stack(need)[:2]

    def _paint_stack(self, need: int):
        """(pad, [scene, G, O], stack): :meth:`_paint_sources`, the three arrays views of one stacked array of
        their planes (scene 3, G 1 or 3, O 3; the scene's only with the identity affine map), so that a frame's
        windows of all three are one gather (session 10)."""
        src = self._psrc
        if src is None or src[0] < need:
            pad = max(need, self._PAINT_PAD)
            e = 2 * self.kr
            parts = (self._scene_cf,) if self.identity_affine else (self._scene_cf, self._G_cf, self._O_cf)
            stack = np.pad(np.concatenate(parts), ((0, 0), (e, pad), (e, pad)), mode="edge")
            c1 = 3 + self._G_cf.shape[0]
            arrs = [stack[:3], stack[3:c1], stack[c1:]] if not self.identity_affine else [
                stack] + [np.pad(a, ((0, 0), (e, pad), (e, pad)), mode="edge") for a in (self._G_cf, self._O_cf)]
            src = self._psrc = (pad, arrs, stack)
        return src

    def _paint_many(self, slots: np.ndarray, jobs: list) -> list:
        """:meth:`_paint_weights` of several frames: ``jobs`` a list of (slot, weights (4, h, w), (i0, i1, j0,
        j1)), each painted into ``slots[slot]``; returns their changed rectangles. With defocus the frames are
        composited together in windows of a common size, (Hm + 4 kr) x (Wm + 4 kr) from (i0 - 2 kr, j0 - 2 kr),
        the same float32 operations per element as :meth:`_paint_weights`: outside a frame's patch its weights
        are (1, 0, 0, 0), which gives that method's window values (scene * 1 + 0, times G plus O, is scene_aff),
        and beyond the image edge the scene, G, O and (where the patch touches that edge) the weights are the
        edge's, which gives its edge replication of the composited window. The sprite's colour products are one
        stacked product (3 x 3 by 3 x N: the same bits for any N and column position; tested), then each frame's
        window is blurred by :meth:`SeparableKernel.apply_small_cf`'s two products on views of the batch buffers
        (the same operands with other leading dimensions: the same bits, tested) and the terms summed for all
        frames at once, in the same order. Without defocus: :meth:`_paint_weights` frame by frame."""
        if not self.kr or len(jobs) < 2:
            return [self._paint_weights(slots[t], m, *b) for t, m, b in jobs]
        return _paint_windows([(self, slots, t, m, b) for t, m, b in jobs])

    def _window_key(self) -> tuple:
        """What frames composited together by :func:`_paint_windows` must share: the blur's radius (render px)
        and number of separable terms, whether the affine map is the identity, the sprite's colours."""
        key = self._wkey
        if key is None:
            k = self.kernel
            key = self._wkey = (self.kr, 0 if k is None else len(k.cols), self.identity_affine, self._G_cf.shape[0],
                                self._sprite_rgb.tobytes())
        return key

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

    def _restore_and_paint_robot(self, pts):
        """The work buffer with the previous frame's painted rectangles restored to the static layer and the
        robot painted for ``pts`` (None: no robot); (buffer, painted rectangles so far), the list kept as the next
        call's rectangles to restore."""
        F = self._work
        for i0, i1, j0, j1 in self._painted:
            F[i0:i1, j0:j1] = self.pre_pad[i0:i1, j0:j1]
        painted = self._painted = []
        if pts is not None:
            rect = self._paint_robot(F, pts)
            if rect is not None:
                painted.append(rect)
        return F, painted

    def pre_noise(self, pts, frame_index: int):
        """The frame before the sensor, padded (Hp, Wp, 3) float32 (a work buffer, valid until the
        next call), and the block-aligned rectangles (i0, i1, j0, j1) where it differs from the
        static layer's. ``pts``: the exposure samples ((K, 2) array or list of (x, y), map px) or None."""
        F, painted = self._restore_and_paint_robot(pts)
        if self.bubble_rgb is not None:
            painted += self._bubbles(F, self.cam.bubbles(frame_index))
        # the 8 x 8 blocks they touch
        return F, [(i0 // 8 * 8, -(-i1 // 8) * 8, j0 // 8 * 8, -(-j1 // 8) * 8) for i0, i1, j0, j1 in painted]

    def _frame_hashes(self, frame_index: int) -> tuple[int, int]:
        """(frame_hash(seed, k, 1), frame_hash(seed, k, 2)), sharing the first two mixing rounds."""
        h = _splitmix(self._seed_mix ^ (int(frame_index) & _M64))
        return _splitmix(h ^ 1), _splitmix(h ^ 2)

    def _block_rows(self) -> np.ndarray:
        """(nb, 8) intp: block (bi, bj)'s (row-major id bi * nbw + bj) 8 rows as indices into the padded frame
        viewed as rows of 24 floats (8 columns x 3): (8 bi + r) nbw + bj (built on first use)."""
        t = self._brows
        if t is None:
            bi, bj = np.divmod(np.arange(self.nb, dtype=np.intp), self.nbw)
            t = self._brows = ((bi * 8)[:, None] + _AR8R) * self.nbw + bj[:, None]
        return t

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

    def _paint(self, pts, frame_index: int):
        """:meth:`pre_noise` for :meth:`render`: the same frame, the bubbles from :meth:`_bubble_list` and a
        bubble over the static layer only composited from ``bubble_rgb - pre_pad`` (the same floats)."""
        F, painted = self._restore_and_paint_robot(pts)
        if self.bubble_rgb is not None:
            s = self.cam.scale
            W, H = self.W, self.H
            op = self.cam.occlusion.opacity
            inv_s = 1.0 / s
            boxes, boxes_f = [], []
            for x, y, rad in self._bubble_list(frame_index):  # _bubble_boxes
                rr = rad + inv_s
                j0 = max(0, int(math.floor((x - rr) * s)))
                j1 = min(W, int(math.ceil((x + rr) * s)) + 1)
                i0 = max(0, int(math.floor((y - rr) * s)))
                i1 = min(H, int(math.ceil((y + rr) * s)) + 1)
                if j0 < j1 and i0 < i1:
                    clear = all(i0 >= b1 or i1 <= b0 or j0 >= c1 or j1 <= c0 for b0, b1, c0, c1 in painted)
                    boxes.append((0, 0, i0, i1, j0, j1, clear, len(boxes)))
                    boxes_f.append((x, y, -op * s, op * (0.5 + rad * s), op))
                    painted.append((i0, i1, j0, j1))
            if boxes:
                _composite_bubbles([(self, F[None], None)], boxes, boxes_f, windows=False)
        return F, painted

    def render(self, pts, frame_index: int) -> np.ndarray:
        """The frame for the exposure samples ``pts`` (or None: no robot) at ``frame_index``."""
        F, painted = self._paint(pts, frame_index)
        h1, h2 = self._frame_hashes(frame_index)
        # background: each 8-row band of the frame from one of the M precomputed realisations
        if self.M > 1:
            o1 = h1 % _RT_LEN
            rows = self._rtab_rows[o1:o1 + self.nbh] + self.band_ids
            out = self._pool_bands.take(rows, axis=0).reshape(self.Hp, self.Wp, 3)
        else:
            out = self.pool[0].reshape(self.Hp, self.Wp, 3).copy()
        if len(painted) == 1 and self.quality is None:  # one rectangle: process it in place
            i0, i1, j0, j1 = painted[0]
            i0, i1, j0, j1 = i0 // 8 * 8, -(-i1 // 8) * 8, j0 // 8 * 8, -(-j1 // 8) * 8
            f = F[i0:i1, j0:j1]
            if self.noise_ab is not None:
                o2 = h2 % self.z_len
                f = self._noisy(f, self.ztab[o2:o2 + f.size].reshape(f.shape))
            out[i0:i1, j0:j1] = self._quantise(f)
        elif painted:  # gather the dirty 8 x 8 blocks, noise, quantise (and JPEG) them together
            dirty = self._dirty
            dirty[:] = False
            for i0, i1, j0, j1 in painted:
                dirty[i0 >> 3:(i1 + 7) >> 3, j0 >> 3:(j1 + 7) >> 3] = True
            # the blocks block-major (n, 8 rows, 8 columns x 3), in row-major block order: each block's 8 row
            # indices into F viewed as rows of 24 floats from a table
            ri = self._block_rows().take(np.flatnonzero(dirty), axis=0)
            n = len(ri)
            f = F.reshape(-1, 24).take(ri, axis=0, out=_scratch("sf", (n, 8, 24)), mode="clip")
            if self.noise_ab is not None:
                o2 = h2 % self.z_len
                f = _noisy_ab(f, self.ztab[o2:o2 + n * 192].reshape(n, 8, 24), self.noise_ab,
                              out=_scratch("ssd", (n, 8, 24)))
            f += np.float32(0.5)  # _quantise, as in _render_chunk
            if self.quality is not None:  # quantised straight into the codec's layout (8 rows, n, 8 columns x 3)
                uT = _scratch("suT", (8, n, 24), np.uint8)
                np.clip(f, np.float32(0.5), np.float32(255.5), out=uT.transpose(1, 0, 2), casting="unsafe")
                _put_rows24(out, ri.T, self._jpeg(uT.reshape(8, n * 8, 3)))
            else:
                u = np.clip(f, np.float32(0.5), np.float32(255.5), out=_scratch("su", (n, 8, 24), np.uint8),
                            casting="unsafe")
                _put_rows24(out, ri, u)
        img = out
        if self.Hp != self.H or self.Wp != self.W:
            img = np.ascontiguousarray(img[:self.H, :self.W])
        return img

    # ------------------------------------------------------------------ batches
    def render_many(self, items) -> np.ndarray:
        """The frames of ``items``, a sequence of (pts, frame_index) as :meth:`render` takes them,
        as one (N, H, W, 3) uint8 array: the same pixels as ``[render(pts, k) for pts, k in items]``
        (tested byte for byte), in chunks of up to :attr:`batch_chunk` frames (:func:`_render_chunk`)."""
        items = list(items)
        out = np.empty((len(items), self.Hp, self.Wp, 3), np.uint8)
        for c0 in range(0, len(items), self.batch_chunk):
            _render_chunk([(self, items[c0:c0 + self.batch_chunk])], out[c0:c0 + self.batch_chunk])
        if self.Hp != self.H or self.Wp != self.W:
            out = np.ascontiguousarray(out[:, :self.H, :self.W])
        return out

    batch_chunk = 64  # frames a batch works on at once (each needs a pre-sensor frame buffer: Hp x Wp x 3 float32)

    def _slots(self, n: int) -> np.ndarray:
        """Work buffers for n frames (n, Hp, Wp, 3) float32, each the padded pre-sensor frame (equal to
        ``pre_pad`` outside what a batch paints; restored block by block after it)."""
        a = self._arena
        if a is None or len(a) < n:
            a = np.empty((n, self.Hp, self.Wp, 3), np.float32)
            a[:] = self.pre_pad
            self._arena = a
        return a[:n]

    def _bubble_delta(self) -> np.ndarray:
        """``bubble_rgb - pre_pad`` (float32, (Hp, Wp, 3), 0 beyond the image; built on first use): a bubble's
        compositing term where the frame is the static layer."""
        d = self._bubble_d
        if d is None:
            d = self._bubble_d = np.zeros((self.Hp, self.Wp, 3), np.float32)
            np.subtract(self.bubble_rgb, self.pre_pad[:self.H, :self.W], out=d[:self.H, :self.W])
        return d

    def _bubble_rgb_pad(self) -> np.ndarray:
        """``bubble_rgb`` padded to (Hp, Wp, 3) (0 beyond the image, where no bubble is composited)."""
        r = self._bubble_rp
        if r is None:
            r = self._bubble_rp = np.zeros((self.Hp, self.Wp, 3), np.float32)
            r[:self.H, :self.W] = self.bubble_rgb
        return r

    def _window_coords(self):
        """Pixel-centre coordinates (map px, float32, ``_xe`` / ``_ye``'s values) of the padded frame's
        columns and rows, a far sentinel beyond the image (a bubble's alpha there is 0)."""
        c = self._win_xy
        if c is None:
            s = self.cam.scale
            x = (np.arange(self.Wp) + 0.5).astype(np.float32) / np.float32(s)
            y = (np.arange(self.Hp) + 0.5).astype(np.float32) / np.float32(s)
            x[self.W:] = np.float32(1e9)
            y[self.H:] = np.float32(1e9)
            c = self._win_xy = (x, y)
        return c

    def _bubble_list(self, frame_index: int) -> list:
        """The visible bubbles' (x, y, radius) at this frame: ``cam.bubbles(frame_index)``'s values
        (:class:`~sourceseek.world.disturbances.BubbleTrack`, built on first use)."""
        tr = self._track
        if tr is None:
            from .disturbances import BubbleTrack

            c = self.cam
            tr = self._track = BubbleTrack(c.occlusion, c.seed, c.map_width, c.map_height)
        return tr(frame_index)

    _BATCH_MAX_K = 16  # motion-blur samples up to which a batch accumulates a frame's weights with the others'
    _BATCH_MAX_AREA = 1600  # and accumulator area (render px)

    def _batch_weights(self, sel: list) -> list:
        """:meth:`_patch_bounds` and :meth:`_robot_weights` of several frames at once, ``sel`` a list
        of (slot, pts) with 2..16 samples each: the same float64 cell arithmetic (vectorised), and the
        same float32 sums in the same order (the background layer starts at K, the samples' templates
        are added in turn, then the patch is scaled by 1/K): sample k of every frame is added to its
        frame's accumulator in one fancy-indexed step over the accumulators' template-sized windows,
        k = 0, 1, ... (the weights are views of a reused buffer: valid until the next call). Returns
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
        starts = np.cumsum(Kk) - Kk
        rows = J[:, 1] - amin[frame] + r0  # each sample's cut template at (rows, cols) of its frame's accumulator
        cols = J[:, 0] - bmin[frame] + c0
        acc = _scratch("wacc", (n, 4, Ha, Wa))
        acc.fill(0)
        acc[:, 0] = Kk.astype(np.float32)[:, None, None]
        # the (th, tw) windows of the accumulators: sample k of every frame added in one fancy-indexed step
        # (one window per frame: no element twice in a step), k = 0, 1, ... in turn (the order render() adds)
        st = acc.strides
        win = _strided(acc, (n, Ha - th + 1, Wa - tw + 1, 4, th, tw),
                       (st[0], st[2], st[3], st[1], st[2], st[3]), writeable=True)
        cs = self._cut_stack.reshape(-1, 4, th, tw)
        for k in range(Kx):
            sk = starts + k if k == 0 or Kx == int(Kk.min()) else (starts + k)[Kk > k]
            u = frame[sk]
            ix = (u, rows[sk], cols[sk])
            w = win[ix]
            w += cs[q[sk]]
            win[ix] = w
        acc *= (1.0 / Kk).astype(np.float32)[:, None, None, None]
        a0 = (amin - R).tolist()
        b0 = (bmin - R).tolist()
        for u, t in enumerate(keep):
            m, pts = sel[t]
            out.append((m, pts, acc[u, :, i0[t] - a0[u]:i1[t] - a0[u], j0[t] - b0[u]:j1[t] - b0[u]],
                        (i0[t], i1[t], j0[t], j1[t])))
        return out

_AR8 = np.arange(8, dtype=np.intp)[:, None]
_JPEG_MAX_BLOCKS = 8187  # blocks side by side in one JPEG image (65,496 px wide; libjpeg allows 65,500)
_V24 = np.dtype("V24")  # one 8-pixel row of a block (8 x 3 uint8) as a single element


def _put_rows24(dst: np.ndarray, rows: np.ndarray, src: np.ndarray) -> None:
    """``dst.reshape(-1, 24)[rows] = src.reshape(rows.shape + (24,))`` for a C-contiguous uint8 ``dst`` and a
    C-contiguous uint8 ``src`` of ``rows.size`` x 24 bytes (in ``rows``' C order): each 24-byte row moved as one
    void element (numpy's ``put`` on them is ~3x faster than the 2-D fancy assignment, the same bytes)."""
    if not dst.flags.c_contiguous or src.size != rows.size * 24:
        raise ValueError("_put_rows24 needs a C-contiguous destination and 24 bytes of source per row")
    if not src.flags.c_contiguous:  # (a strided view: the 2-D fancy assignment reads it in place)
        dst.reshape(-1, 24)[rows] = src.reshape(rows.shape + (24,))
        return
    np.put(dst.reshape(-1).view(_V24), rows.reshape(-1), src.reshape(-1).view(_V24))


def _jpeg_packed(codec: JpegCodec, u: np.ndarray) -> np.ndarray:
    """JPEG round trip of (8, G, 8, 3) uint8 blocks side by side (in images of at most 4,096 blocks)."""
    G = u.shape[1]
    if G <= _JPEG_MAX_BLOCKS:
        return codec(u.reshape(8, G * 8, 3)).reshape(8, G, 8, 3)
    return np.concatenate([_jpeg_packed(codec, np.ascontiguousarray(u[:, g:g + _JPEG_MAX_BLOCKS]))
                           for g in range(0, G, _JPEG_MAX_BLOCKS)], axis=1)


def _noisy_ab(f: np.ndarray, z: np.ndarray, ab, out: np.ndarray | None = None) -> np.ndarray:
    """f + sqrt(A max(f, 0) + B) z in float32, (A, B) = ``ab`` (:meth:`DegradedRenderer._noisy`);
    into ``out`` if given (not ``f``)."""
    sd = _noisy_sd(f, ab, out)
    sd *= z
    sd += f
    return sd


def _noisy_sd(f: np.ndarray, ab, out: np.ndarray | None = None) -> np.ndarray:
    """The sensor noise's standard deviation sqrt(A max(f, 0) + B) in float32 (:func:`_noisy_ab`'s first steps)."""
    a, b = ab
    sd = np.maximum(f, np.float32(0), out=out)
    sd *= np.float32(a)
    sd += np.float32(b)
    np.sqrt(sd, out=sd)
    return sd


_BANDS: dict = {}  # (taps, size, side) -> SeparableKernel._band's banded matrix (shared by kernels with equal taps)
_BANDS_MAX_BYTES = 64 << 20  # cleared beyond (the benchmark's camera: 26 sizes, 0.2 MB in 3,000 frames)
_TEMPLATES: dict = {}  # DegradedRenderer._template_key -> the phase templates (_streak_templates)
_SCRATCH = threading.local()


def _scratch(name: str, shape: tuple, dtype=np.float32, zero: bool = False) -> np.ndarray:
    """A work array of ``shape`` kept between calls (per thread; contents undefined). The chunk's
    temporaries are 0.1-1 MB each: allocated afresh every chunk, they come from fresh pages (measured
    here: ~20 page faults a frame, ~2 us each), so they are reused instead."""
    try:
        bufs = _SCRATCH.bufs
    except AttributeError:
        bufs = _SCRATCH.bufs = {}
    n = math.prod(shape)
    b = bufs.get((name, dtype))
    if b is None or len(b) < n:
        b = bufs[(name, dtype)] = (np.zeros if zero else np.empty)(max(n, 0 if b is None else len(b) * 3 // 2), dtype)
    return b[:n].reshape(shape)


_AR = np.arange(4096, dtype=np.intp)
_AR8R = np.arange(8, dtype=np.intp)[None, :]


def _render_chunk(pieces: list, out: np.ndarray) -> None:
    """Render the frames of ``pieces``, a list of (renderer, [(pts, frame_index), ...]) whose renderers share
    the image geometry (scale, H, W), into ``out`` (N, Hp, Wp, 3) uint8, N their total, in order: the pixels
    of each renderer's :meth:`DegradedRenderer.render` (tested byte for byte).

    Per frame the robot and the bubbles are painted into a work slot (:func:`_chunk_robot`: the weights of all
    frames with the same phase templates in one batch; :func:`_composite_bubbles`: all boxes' alphas in one
    batch), then the chunk's dirty 8 x 8 blocks are gathered in one take into one (G, 8, 8 x 3) array in
    render()'s block order (frame, block row, block column) and the slots restored; then the sensor noise (each
    frame's blocks take render()'s slice of the noise table, all frames of one sensor in one pass),
    quantisation and one JPEG round trip per quality (4:4:4: JPEG blocks are independent), scattered into the
    frames over the background pool's bands. The chunk's temporaries are reused buffers (:func:`_scratch`)."""
    pipe0 = pieces[0][0]
    nbh, nbw, Hp = pipe0.nbh, pipe0.nbw, pipe0.Hp
    N = len(out)
    dirty = np.zeros((N, nbh, nbw), bool)
    boxes: list = []  # per bubble box: (piece, slot, i0, i1, j0, j1, over the static layer only), in each frame's order
    boxes_f: list = []  # and its alpha's parameters (x, y, -opacity s, opacity (0.5 + radius s), opacity)
    o2s = [0] * N
    rect_mode: dict = {}  # frames render() noises in place (one rectangle, no JPEG): row-major noise
    painted = []
    m0 = 0
    try:
        for pipe, items in pieces:
            painted.append((pipe, pipe._slots(len(items)), [None] * len(items)))
        _chunk_robot(painted, pieces)
        for pi, (pipe, items) in enumerate(pieces):
            n = len(items)
            slots, rects = painted[pi][1:]
            s = pipe.cam.scale
            W, H = pipe.W, pipe.H
            bub = pipe.bubble_rgb is not None
            if bub:
                op = pipe.cam.occlusion.opacity
                inv_s = 1.0 / s
            ks = [int(k) for _, k in items]
            if n >= 8:  # _frame_hashes of all frames at once (uint64 arithmetic wraps as the Python ints are masked)
                h1s, h2s = _frame_hashes_np(pipe._seed_mix, ks)
                o1s = (h1s % np.uint64(_RT_LEN)).tolist()
                o2s[m0:m0 + n] = h2s.tolist()
            else:
                o1s = []
                for t in range(n):
                    h1, h2 = pipe._frame_hashes(ks[t])
                    o1s.append(h1 % _RT_LEN)
                    o2s[m0 + t] = h2
            if n >= 8:
                _piece_boxes(pipe, pi, rects, ks, dirty[m0:m0 + n], boxes, boxes_f, rect_mode, m0)
            for t in range(n if n < 8 else 0):  # (the same, frame by frame)
                m = m0 + t
                k = ks[t]
                nr = 0
                r = rects[t]
                if r is not None:
                    i0, i1, j0, j1 = r
                    dirty[m, i0 >> 3:(i1 + 7) >> 3, j0 >> 3:(j1 + 7) >> 3] = True
                    nr = 1
                if bub:
                    drawn = [] if r is None else [r]
                    nb = 0  # the box's place among the frame's bubbles (its layer)
                    for x, y, rad in pipe._bubble_list(k):  # DegradedRenderer._bubble_boxes
                        rr = rad + inv_s
                        j0 = max(0, int(math.floor((x - rr) * s)))
                        j1 = min(W, int(math.ceil((x + rr) * s)) + 1)
                        i0 = max(0, int(math.floor((y - rr) * s)))
                        i1 = min(H, int(math.ceil((y + rr) * s)) + 1)
                        if j0 < j1 and i0 < i1:
                            dirty[m, i0 >> 3:(i1 + 7) >> 3, j0 >> 3:(j1 + 7) >> 3] = True
                            # over the static layer only (no robot, no earlier bubble there): rgb - f is
                            # the precomputed bubble_rgb - pre_pad
                            clear = True
                            for b0, b1, c0, c1 in drawn:
                                if i0 < b1 and i1 > b0 and j0 < c1 and j1 > c0:
                                    clear = False
                                    break
                            drawn.append((i0, i1, j0, j1))
                            boxes.append((pi, t, i0, i1, j0, j1, clear, nb))
                            nb += 1
                            boxes_f.append((x, y, -op * s, op * (0.5 + rad * s), op))
                            nr += 1
                            r = (i0, i1, j0, j1)
                if nr == 1 and pipe.quality is None:
                    rect_mode[m] = ((r[3] + 7) >> 3) - (r[2] >> 3)  # its width in blocks
            # the background: each frame's 8-row bands from the pool
            o = out[m0:m0 + n]
            if pipe.M > 1:
                if n == 1:
                    rows = pipe._rtab_rows[o1s[0]:o1s[0] + nbh] + pipe.band_ids
                else:
                    rows = (pipe._rtab_rows[np.array(o1s, np.intp)[:, None] + pipe.band_ids] + pipe.band_ids).reshape(-1)
                pipe._pool_bands.take(rows, axis=0, out=o.reshape(n * nbh, -1), mode="clip")
            else:
                o[:] = pipe.pool[0].reshape(Hp, pipe.Wp, 3)
            m0 += n
        if boxes:
            bw = _composite_bubbles(painted, boxes, boxes_f)
        bm, bi, bj = np.nonzero(dirty)
        G = len(bm)
        f = None
        if G:
            # the dirty blocks, block-major (G, 8 rows, 8 columns x 3): row r of block g is the 24 floats of
            # the slot's row 8 bi + r from column 8 bj
            f = _scratch("f", (G, 8, 24))
            cnt = np.bincount(bm, minlength=N)
            ends = np.cumsum(cnt).tolist()
            base = (bm * Hp + bi * 8) * nbw + bj
            m0 = g0 = 0
            for pipe, slots, rects in painted:
                m1 = m0 + len(rects)
                g1 = ends[m1 - 1]
                if g1 > g0:
                    ri = (base[g0:g1] - m0 * Hp * nbw)[:, None] + _AR8R * nbw
                    slots.reshape(-1, 24).take(ri, axis=0, out=f[g0:g1], mode="clip")
                m0, g0 = m1, g1
        pre_rects = painted
        painted = []
        for pipe, slots, rects in pre_rects:  # the slots restored where the robot was painted
            pre = pipe.pre_pad
            rs = [(t, r) for t, r in enumerate(rects) if r is not None]
            if len(rs) > 4:  # in windows of the largest rectangle's size, all in one call
                hw = (max(r[1] - r[0] for _, r in rs), max(r[3] - r[2] for _, r in rs))
                ix = (np.array([t for t, _ in rs], np.intp), np.array([min(r[0], pipe.Hp - hw[0]) for _, r in rs], np.intp),
                      np.array([min(r[2], pipe.Wp - hw[1]) for _, r in rs], np.intp))
                _box_windows(slots, hw)[ix] = _box_windows(pre[None], hw)[(0,) + ix[1:]]
            else:
                for t, (i0, i1, j0, j1) in rs:
                    slots[t, i0:i1, j0:j1] = pre[i0:i1, j0:j1]
        if boxes and bw is not None:  # and where the bubbles were: the windows, one call per size class
            pipe, slots, _ = pre_rects[0]
            for hw, ix in bw:
                _box_windows(slots, hw)[ix] = _box_windows(pipe.pre_pad[None], hw)[(0,) + ix[1:]]
        else:
            for pi, t, i0, i1, j0, j1, _, _ in boxes:
                pipe, slots, _ = pre_rects[pi]
                slots[t, i0:i1, j0:j1] = pipe.pre_pad[i0:i1, j0:j1]
    except BaseException:
        for pipe, _, _ in painted:
            pipe._arena = None  # a half-painted chunk: rebuild the slots next time
        raise
    if not G:
        return
    # sensor noise: frame m's c blocks take ztab[o2 : o2 + 192 c] in block order (row-major over the
    # rectangle for a frame noised in place)
    cnt = cnt.tolist()
    m0 = g0 = 0
    segs = []  # per piece: (renderer, g0, g1)
    for pipe, items in pieces:
        m1 = m0 + len(items)
        g1 = g0 + sum(cnt[m0:m1])
        segs.append((pipe, g0, g1, m0, m1))
        m0, g0 = m1, g1
    abs_ = {pipe.noise_ab for pipe, *_ in segs}
    if len(abs_) == 1:
        runs = [(segs[0][0].noise_ab, 0, G, segs)]
    else:
        runs = [(p.noise_ab, g0, g1, [(p, g0, g1, m0, m1)]) for p, g0, g1, m0, m1 in segs]
    for ab, g0, g1, ss in runs:
        if ab is None or g1 == g0:
            continue
        # _noisy_ab with its product by the normals taken frame by frame from the table (session 10: no
        # concatenated copy of them; the same products)
        fg = f[g0:g1]
        sd = _noisy_sd(fg, ab, _scratch("sd", (g1 - g0, 8, 24)))
        s0 = 0
        for pipe, _, _, m0, m1 in ss:
            zt, zl = pipe.ztab, pipe.z_len
            for m in range(m0, m1):
                c = cnt[m]
                if c:
                    o2 = o2s[m] % zl
                    z = zt[o2:o2 + c * 192]
                    wb = rect_mode.get(m)
                    if wb is not None:  # (hb 8, wb 8, 3) row-major, to blocks in (bi, bj) order
                        v = sd[s0:s0 + c].reshape(c // wb, wb, 8, 24)
                        v *= z.reshape(c // wb, 8, wb, 24).transpose(0, 2, 1, 3)
                    else:
                        v = sd[s0:s0 + c]
                        v *= z.reshape(c, 8, 24)
                    s0 += c
        sd += fg
        if g1 - g0 == G:
            f = sd
        else:
            f[g0:g1] = sd
    # _quantise: clip(f, 0, 255) + 0.5 cast to uint8 is clip(f + 0.5, 0.5, 255.5) cast (f + 0.5 is the same
    # float where f is in range, and both clip to 0.5 / 255.5 outside it), in one pass less
    f += np.float32(0.5)
    qs = {pipe.quality for pipe, *_ in segs}
    if len(qs) == 1:  # quantised straight into the JPEG codec's layout (8 rows, G, 8 columns x 3): one pass less
        uT = _scratch("uT", (8, G, 24), np.uint8)
        u = uT.transpose(1, 0, 2)
    else:
        u = _scratch("u", f.shape, np.uint8)
    np.clip(f, np.float32(0.5), np.float32(255.5), out=u, casting="unsafe")
    # JPEG (blocks side by side, (8 rows, G, 8 columns x 3)) and the scatter into the frames
    base = (bm * Hp + bi * 8) * nbw + bj
    groups = [(next(iter(qs)), None)] if len(qs) == 1 else [
        (q, np.concatenate([np.arange(g0, g1) for p, g0, g1, _, _ in segs if p.quality == q])) for q in qs]
    for q, gsel in groups:
        ug = u if gsel is None else u[gsel]
        bg = base if gsel is None else base[gsel]
        if q is None:
            _put_rows24(out, bg[:, None] + _AR8R * nbw, ug)
        else:
            if gsel is not None:
                uT = _scratch("uT", (8, len(bg), 24), np.uint8)
                np.copyto(uT, ug.transpose(1, 0, 2))
            dec = _jpeg_packed(jpeg_codec(q), uT.reshape(8, len(bg), 8, 3))
            _put_rows24(out, bg[None, :] + _AR8 * nbw, dec)


def _piece_boxes(pipe, pi: int, rects: list, ks: list, dirty: np.ndarray, boxes: list, boxes_f: list,
                 rect_mode: dict, m0: int) -> None:
    """:func:`_render_chunk`'s per-frame bookkeeping for one piece, vectorised over its frames: the bubbles' boxes
    (:meth:`DegradedRenderer._bubble_boxes`' float64 arithmetic, then ints; each frame's in its order, with its
    layer and whether it lies over the static layer only: no overlap with the frame's robot rectangle or an
    earlier box), appended to ``boxes`` / ``boxes_f``; the 8 x 8 blocks the robot's rectangles and the boxes
    touch marked in ``dirty`` (the piece's (n, nbh, nbw) slice); the frames render() noises in place."""
    n = len(ks)
    s = pipe.cam.scale
    W, H = pipe.W, pipe.H
    rt = [t for t in range(n) if rects[t] is not None]
    rob = np.zeros((n, 4), np.intp)  # (0, 0, 0, 0): overlaps nothing
    if rt:
        rob[rt] = [rects[t] for t in rt]
    fr = np.array(rt, np.intp)
    q0, q1, r0, r1 = rob[rt].T if rt else (np.zeros(0, np.intp),) * 4
    nv = 0
    if pipe.bubble_rgb is not None:
        allb, bf = [], []
        for t in range(n):
            bl = pipe._bubble_list(ks[t])
            allb += bl
            bf += [t] * len(bl)
        if allb:
            B = np.array(allb, np.float64)
            F = np.array(bf, np.intp)
            rr = B[:, 2] + 1.0 / s
            j0 = np.maximum(np.floor((B[:, 0] - rr) * s), 0)
            j1 = np.minimum(np.ceil((B[:, 0] + rr) * s) + 1, W)
            i0 = np.maximum(np.floor((B[:, 1] - rr) * s), 0)
            i1 = np.minimum(np.ceil((B[:, 1] + rr) * s) + 1, H)
            ok = np.flatnonzero((j0 < j1) & (i0 < i1))
            nv = len(ok)
        if nv:
            B, F = B[ok], F[ok]
            i0, i1, j0, j1 = (a[ok].astype(np.intp) for a in (i0, i1, j0, j1))
            layer = np.arange(nv) - np.searchsorted(F, F)  # its place among the frame's boxes
            rb = rob[F]
            clear = ~((i0 < rb[:, 1]) & (i1 > rb[:, 0]) & (j0 < rb[:, 3]) & (j1 > rb[:, 2]))
            for d in range(1, int(layer.max()) + 1):  # no overlap with the frame's earlier boxes
                e = np.flatnonzero(layer >= d)
                p = e - d
                clear[e] &= ~((i0[e] < i1[p]) & (i1[e] > i0[p]) & (j0[e] < j1[p]) & (j1[e] > j0[p]))
            op = pipe.cam.occlusion.opacity
            a3 = np.float64(-op * s)
            boxes += zip([pi] * nv, F.tolist(), i0.tolist(), i1.tolist(), j0.tolist(), j1.tolist(), clear.tolist(),
                         layer.tolist())
            boxes_f += zip(B[:, 0].tolist(), B[:, 1].tolist(), [float(a3)] * nv,
                           (op * (0.5 + B[:, 2] * s)).tolist(), [op] * nv)
            fr = np.concatenate([fr, F])
            q0, q1, r0, r1 = (np.concatenate([a, b]) for a, b in ((q0, i0), (q1, i1), (r0, j0), (r1, j1)))
    if not len(fr):
        return
    nbh, nbw = dirty.shape[1:]
    bi0, bj0 = q0 >> 3, r0 >> 3
    nr, nc = ((q1 + 7) >> 3) - bi0, ((r1 + 7) >> 3) - bj0
    cnt = nr * nc  # each rectangle's blocks, row-major, as flat indices into dirty
    rid = np.repeat(np.arange(len(fr)), cnt)
    loc = np.arange(len(rid)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ncr = nc[rid]
    dirty.reshape(-1)[(fr[rid] * nbh + bi0[rid] + loc // ncr) * nbw + bj0[rid] + loc % ncr] = True
    if pipe.quality is None:  # frames with one rectangle: its width in blocks
        per = np.bincount(fr, minlength=n)
        for u in np.flatnonzero(per[fr] == 1).tolist():
            rect_mode[m0 + int(fr[u])] = int(nc[u])


def _chunk_robot(painted: list, pieces: list) -> None:
    """Paint the chunk's robots into their work slots as :meth:`DegradedRenderer._paint_robot` does, filling
    ``painted[piece][2][slot]`` with each frame's changed rectangle (or None). The frames with 2..16
    exposure samples of renderers sharing the phase templates get their weights in one
    :meth:`DegradedRenderer._batch_weights` call (same arithmetic per frame), the others frame by frame; each
    renderer's frames are then composited and blurred by one :meth:`DegradedRenderer._paint_many` call."""
    groups: dict = {}
    jobs: dict = {}  # per piece: [(slot, weights, bounds)]
    for pi, (pipe, items) in enumerate(pieces):
        slots = painted[pi][1]
        for t, (pts, _) in enumerate(items):
            if pts is None:
                continue
            if isinstance(pts, np.ndarray):
                pts = [tuple(p) for p in pts.tolist()]
            if 2 <= len(pts) <= pipe._BATCH_MAX_K:
                groups.setdefault(pipe._template_key(), []).append((pi, t, pts))
            else:
                b = pipe._patch_bounds(pts)
                if b[0] < b[1] and b[2] < b[3]:
                    jobs.setdefault(pi, []).append((t, pipe._robot_weights(pts, *b), b))
    for sel in groups.values():
        pipe0 = painted[sel[0][0]][0]
        if len(sel) == 1:  # nothing to share
            pi, t, pts = sel[0]
            b = pipe0._patch_bounds(pts)
            if b[0] < b[1] and b[2] < b[3]:
                jobs.setdefault(pi, []).append((t, pipe0._robot_weights(pts, *b), b))
            continue
        batch: dict = {}
        for u, pts, w, b in pipe0._batch_weights([(u, pts) for u, (_, _, pts) in enumerate(sel)]):
            if w is not None:
                pi, t, _ = sel[u]
                batch.setdefault(pi, []).append((t, w, b))
        _paint_jobs(painted, batch)  # now: the weights are views of _batch_weights' reused buffer
    _paint_jobs(painted, jobs)


def _paint_windows(jobs: list) -> list:
    """:meth:`DegradedRenderer._paint_weights` of several frames, ``jobs`` a list of (renderer, slots, slot, weights
    (4, h, w), (i0, i1, j0, j1)), each painted into ``slots[slot]``, the renderers with defocus, the same image size
    and the same :meth:`DegradedRenderer._window_key`; returns their changed rectangles. The frames are composited
    together in windows of a common size, (Hm + 4 kr) x (Wm + 4 kr) from (i0 - 2 kr, j0 - 2 kr), the same float32
    operations per element as :meth:`DegradedRenderer._paint_weights`: outside a frame's patch its weights are (1, 0,
    0, 0), which gives that method's window values (scene * 1 + 0, times G plus O, is scene_aff), and beyond the
    image edge the scene, G, O and (where the patch touches that edge) the weights are the edge's, which gives its
    edge replication of the composited window. The scene, G and O windows come from each renderer's padded sources
    (:meth:`DegradedRenderer._paint_sources`; one gather per renderer, session 7: the frames of several renderers,
    e.g. render_frames' one frame per camera, in one batch). The sprite's colour products are one stacked product
    (3 x 3 by 3 x N: the same bits for any N and column position; tested), then each frame's window is blurred by
    :meth:`SeparableKernel.apply_small_cf`'s two products (its own renderer's matrices) on views of the batch
    buffers (the same operands with other leading dimensions: the same bits, tested) and the terms summed for all
    frames at once, in the same order."""
    pipe0 = jobs[0][0]
    kr = pipe0.kr
    n = len(jobs)
    e = 2 * kr
    H, W = pipe0.H, pipe0.W
    hs = [b[1] - b[0] for *_, b in jobs]
    ws = [b[3] - b[2] for *_, b in jobs]
    Hm, Wm = max(hs), max(ws)
    Hw, Ww = Hm + 2 * e, Wm + 2 * e
    M = _scratch("pm", (n, 4, Hw, Ww))
    M[:, 0] = 1
    M[:, 1:] = 0
    for u, (_, _, _, m, (i0, i1, j0, j1)) in enumerate(jobs):
        Mu = M[u]
        Mu[:, e:e + hs[u], e:e + ws[u]] = m
        if i0 == 0:  # the patch at the image's edge: the weights beyond it are the edge's
            Mu[:, :e] = Mu[:, e:e + 1]
        if i1 == H:
            Mu[:, e + hs[u]:] = Mu[:, e + hs[u] - 1:e + hs[u]]
        if j0 == 0:
            Mu[:, :, :e] = Mu[:, :, e:e + 1]
        if j1 == W:
            Mu[:, :, e + ws[u]:] = Mu[:, :, e + ws[u] - 1:e + ws[u]]
    affine = not pipe0.identity_affine
    groups: dict = {}  # renderer -> the indices of its frames
    for u, job in enumerate(jobs):
        groups.setdefault(id(job[0]), (job[0], []))[1].append(u)
    Cg = pipe0._G_cf.shape[0]
    if len(groups) == 1:  # one renderer: its windows by one gather (origins (i0 - e, j0 - e) padded by e)
        pad, _, stack = pipe0._paint_stack(Hm + e)
        Ws = W + e + pad
        org = np.array([b[0] * Ws + b[2] for *_, b in jobs], np.intp)
        allw = _flat_windows(stack, Hw, Ww)[org]
    else:  # (the scene, G and O windows of a frame as one copy of its renderer's stacked planes)
        allw = _scratch("pall", (n, 3 + Cg + 3 if affine else 3, Hw, Ww))
        for pipe, us in groups.values():
            pad, _, stack = pipe._paint_stack(Hm + e)
            if len(us) == 1:
                u = us[0]
                i0, j0 = jobs[u][4][0], jobs[u][4][2]
                allw[u] = stack[:, i0:i0 + Hw, j0:j0 + Ww]
                continue
            Ws = W + e + pad
            org = np.array([jobs[u][4][0] * Ws + jobs[u][4][2] for u in us], np.intp)
            allw[us] = _flat_windows(stack, Hw, Ww)[org]
    win = allw[:, :3]
    if affine:
        gw, ow = allw[:, 3:3 + Cg], allw[:, 3 + Cg:]
    win *= M[:, :1]
    win += np.matmul(pipe0._sprite_rgb, M[:, 1:].reshape(n, 3, Hw * Ww),
                     out=_scratch("psp", (n, 3, Hw * Ww))).reshape(n, 3, Hw, Ww)
    if affine:
        win *= gw
        win += ow
    R = len(pipe0.kernel.cols)
    Ho, Wo = Hm + e, Wm + e
    ob = _scratch("pob", (n, R, 3, Ho, Wo), zero=True)
    rects = []
    for u, (pipe, _, _, _, (i0, i1, j0, j1)) in enumerate(jobs):
        oi0, oi1, oj0, oj1 = max(0, i0 - kr), min(H, i1 + kr), max(0, j0 - kr), min(W, j1 + kr)
        ho, wo = oi1 - oi0, oj1 - oj0
        ro, co = oi0 - i0 + kr, oj0 - j0 + kr  # the window (oi0 - kr, oj0 - kr) in the frame's batch window
        cv, ch = pipe.kernel._matrices(ho + e, wo + e)
        np.matmul(np.matmul(cv, win[u, :, ro:ro + ho + e, co:co + wo + e][None]), ch, out=ob[u, :, :, :ho, :wo])
        rects.append((oi0, oi1, oj0, oj1))
    # apply_small_cf's sum over the terms, in the same order, written channel-last (the slots' layout)
    accT = _scratch("pacc", (n, Ho, Wo, 3))
    acc = accT.transpose(0, 3, 1, 2)
    if R > 1:
        np.add(ob[:, 0], ob[:, 1], out=acc)
    else:
        acc[...] = ob[:, 0]
    for r in range(2, R):
        acc += ob[:, r]
    for u, (_, slots, t, _, _) in enumerate(jobs):
        oi0, oi1, oj0, oj1 = rects[u]
        slots[t, oi0:oi1, oj0:oj1] = accT[u, :oi1 - oi0, :oj1 - oj0]
    return rects


def _paint_jobs(painted: list, jobs: dict) -> None:
    """Paint each piece's (slot, weights, bounds) jobs, the rectangles into ``painted[piece][2]``: with defocus the
    frames of all pieces whose renderers share :meth:`DegradedRenderer._window_key` in one :func:`_paint_windows`
    call (session 7; before, one :meth:`DegradedRenderer._paint_many` call per piece, frame by frame for a piece of
    one frame), without defocus frame by frame."""
    groups: dict = {}
    for pi, js in jobs.items():
        pipe, slots, rects = painted[pi]
        if not pipe.kr:
            for (t, _, _), r in zip(js, pipe._paint_many(slots, js)):
                rects[t] = r
            continue
        groups.setdefault(pipe._window_key(), []).extend((pipe, slots, t, m, b, rects) for t, m, b in js)
    for g in groups.values():
        if len(g) == 1:
            pipe, slots, t, m, b, rects = g[0]
            rects[t] = pipe._paint_weights(slots[t], m, *b)
            continue
        for (_, _, t, _, _, rects), r in zip(g, _paint_windows([j[:5] for j in g])):
            rects[t] = r


def _strided(a: np.ndarray, shape: tuple, strides: tuple, writeable: bool) -> np.ndarray:
    """``np.lib.stride_tricks.as_strided(a, shape, strides, writeable=...)`` (a view of ``a``'s memory from its
    first element); for a C-contiguous ``a`` built directly as an ndarray on its buffer (~0.4 us against ~3 us)."""
    if not a.flags.c_contiguous:
        return np.lib.stride_tricks.as_strided(a, shape, strides, writeable=writeable)
    v = np.ndarray(shape, a.dtype, a, 0, strides)
    if not writeable or not a.flags.writeable:
        v.flags.writeable = False
    return v


def _box_windows(a: np.ndarray, hw: tuple) -> np.ndarray:
    """The (h, w) windows of ``a`` (n, Hp, Wp, 3) as a writeable view (n, Hp - h + 1, Wp - w + 1, h, w, 3):
    element [m, i, j] is ``a[m, i:i + h, j:j + w]``."""
    h, w = hw
    n, Hp, Wp, c = a.shape
    st = a.strides
    return _strided(a, (n, Hp - h + 1, Wp - w + 1, h, w, c),
                                           (st[0], st[1], st[2], st[1], st[2], st[3]), writeable=a.flags.writeable)


def _flat_windows(a: np.ndarray, h: int, w: int) -> np.ndarray:
    """The (h, w) windows of a C-contiguous (C, Hs, Ws) array as a read-only view (L, C, h, w) indexed by the
    window origin's flat offset i * Ws + j (fancy-index it: ``take`` would first copy the whole view); only
    offsets of windows inside the array are valid."""
    c, Hs, Ws = a.shape
    st = a.strides
    L = (Hs - h) * Ws + Ws - w + 1
    return _strided(a, (L, c, h, w), (st[2], st[0], st[1], st[2]), writeable=False)


def _size_classes(hs: np.ndarray, ws: np.ndarray) -> list:
    """Indices of boxes (heights ``hs``, widths ``ws``) in up to 4 classes by size: height and width each up to
    0.6 of the largest or above (boxes cut by the image edge are long and thin, some bubbles small), so that
    :func:`_composite_bubbles` computes each class in windows of its own size (on this benchmark's frames
    ~0.74 of the single common window's area, at one comparison per box)."""
    key = (hs * 5 <= hs.max() * 3).astype(np.intp) + 2 * (ws * 5 <= ws.max() * 3)
    return [c for c in (np.flatnonzero(key == k) for k in range(4)) if len(c)]


def _bubble_alpha_boxes(xe, ye, org: np.ndarray, hm: int, wm: int, boxes_f: list, tag: str) -> np.ndarray:
    """The alphas (n, hm, wm, 3) float32 of boxes of windows at ``org`` ((n, 2) column, row) on the pixel-centre
    coordinates ``xe`` / ``ye`` (:meth:`DegradedRenderer._bubble_alphas`' arithmetic, per pixel and box; reused
    buffers named by ``tag``)."""
    n = len(org)
    ar = _AR if max(hm, wm) <= len(_AR) else np.arange(max(hm, wm), dtype=np.intp)
    xs = xe.take(org[:, :1] + ar[:wm], out=_scratch("bx" + tag, (n, wm)), mode="clip")
    ys = ye.take(org[:, 1:] + ar[:hm], out=_scratch("by" + tag, (n, hm)), mode="clip")
    par = np.array(boxes_f, np.float32).T
    xs -= par[0][:, None]
    ys -= par[1][:, None]
    xs *= xs
    ys *= ys
    d = np.add(xs[:, None, :], ys[:, :, None], out=_scratch("bd" + tag, (n, hm, wm)))
    np.sqrt(d, out=d)
    d *= par[2][:, None, None]
    d += par[3][:, None, None]
    # a = opacity * clip(0.5 - (dist - radius) * s, 0, 1) (clip is maximum then minimum), once per colour channel:
    # no broadcast over the channels in the compositing (which numpy runs ~3x slower)
    a = _scratch("ba" + tag, (n, hm, wm, 3))
    np.clip(d, np.float32(0), par[4][:, None, None], out=a[..., 0])
    a[..., 1] = a[..., 0]
    a[..., 2] = a[..., 0]
    return a


def _composite_bubbles(painted: list, boxes: list, boxes_f: list, windows: bool | None = None):
    """Composite the chunk's bubbles into the work slots (:func:`_render_chunk`), each frame's in turn, as
    render() does: ``t = rgb - f; t *= alpha; f += t`` per pixel and channel (where the slot is the static
    layer, ``t = (bubble_rgb - pre_pad) * alpha``, the same floats), the alphas of all boxes in one batch
    over their common size (:meth:`DegradedRenderer._bubble_alphas`' arithmetic).

    With one renderer in the chunk the boxes are composited in windows: split into up to 4 classes by size
    (:func:`_size_classes`), each class's alphas in one batch over its common size and its boxes composited
    in windows of that size (the box's origin, moved in where the window would leave the slot), one call per
    step for all frames' first bubbles of the class, then for their second, ... (layer by layer across the
    classes: a frame's bubbles in its order): a window's pixels outside its box get alpha 0 (they lie more
    than the radius + 1.5 render px from the centre, and the coordinates beyond the image are far away), so f
    there is rewritten unchanged, and within one step the windows are in different slots. Returns the
    classes' window sizes and indices [((h, w), index)] (for the slots' restore), or None box by box."""
    pipe0 = painted[0][0]
    s = pipe0.cam.scale
    n = len(boxes)
    if windows is None:
        windows = len(painted) == 1
    if windows:
        pipe, slots, _ = painted[0]
        Hp, Wp = pipe0.Hp, pipe0.Wp
        xe, ye = pipe0._window_coords()
        hs = np.array([b[3] - b[2] for b in boxes], np.intp)
        ws = np.array([b[5] - b[4] for b in boxes], np.intp)
        steps = []  # (layer, class, g0, g1)
        classes = []
        for c, idx in enumerate(_size_classes(hs, ws)):
            # the class's boxes grouped by (layer, over the static layer only): each step's alphas a slice
            idx = sorted(idx.tolist(), key=lambda k: (boxes[k][7], not boxes[k][6]))
            bx = [boxes[k] for k in idx]
            hm, wm = int(hs[idx].max()), int(ws[idx].max())
            org = np.array([(min(b[4], Wp - wm), min(b[2], Hp - hm)) for b in bx], np.intp)
            a = _bubble_alpha_boxes(xe, ye, org, hm, wm, [boxes_f[k] for k in idx], str(c))
            bm = np.array([b[1] for b in bx], np.intp)
            classes.append(((hm, wm), bx, org, a, bm))
            g0 = 0
            while g0 < len(bx):
                key = bx[g0][6:8]
                g1 = g0 + 1
                while g1 < len(bx) and bx[g1][6:8] == key:
                    g1 += 1
                steps.append((key[1], c, g0, g1))
                g0 = g1
        steps.sort(key=lambda st: st[:2])  # layer by layer (within a layer: different frames)
        Fw = [_box_windows(slots, hw) for hw, *_ in classes]
        Dw = [_box_windows(pipe._bubble_delta()[None], hw)[0] for hw, *_ in classes]
        Rw = [_box_windows(pipe._bubble_rgb_pad()[None], hw)[0] for hw, *_ in classes]
        for _, c, g0, g1 in steps:
            _, bx, org, a, bm = classes[c]
            F = Fw[c]
            wi, wj, ms = org[g0:g1, 1], org[g0:g1, 0], bm[g0:g1]
            fw = F[ms, wi, wj]
            if bx[g0][6]:  # f is pre_pad in the box: rgb - f is bubble_rgb - pre_pad
                t = Dw[c][wi, wj]
            else:
                t = Rw[c][wi, wj]
                t -= fw
            t *= a[g0:g1]
            fw += t
            F[ms, wi, wj] = fw
        return [(hw, (bm, org[:, 1], org[:, 0])) for hw, _, org, _, bm in classes]
    xe, ye = pipe0._xe, pipe0._ye
    hm = max(b[3] - b[2] for b in boxes)
    wm = max(b[5] - b[4] for b in boxes)
    if wm > len(xe) - pipe0.W or hm > len(ye) - pipe0.H:  # (a bubble larger than planned for)
        xe = pipe0._xe = (np.arange(pipe0.W + wm) + 0.5).astype(np.float32) / np.float32(s)
        ye = pipe0._ye = (np.arange(pipe0.H + hm) + 0.5).astype(np.float32) / np.float32(s)
    a = _bubble_alpha_boxes(xe, ye, np.array([(b[4], b[2]) for b in boxes], np.intp), hm, wm, boxes_f, "")
    t = _scratch("bt", (hm, wm, 3))
    for k, (pi, m, i0, i1, j0, j1, clear, _) in enumerate(boxes):
        pipe, slots, _ = painted[pi]
        f = slots[m, i0:i1, j0:j1]
        tt = t[:i1 - i0, :j1 - j0]
        if clear:  # f is pre_pad here: rgb - f is bubble_rgb - pre_pad, the same float32 difference
            np.multiply(pipe._bubble_delta()[i0:i1, j0:j1], a[k, :i1 - i0, :j1 - j0], out=tt)
        else:
            np.subtract(pipe.bubble_rgb[i0:i1, j0:j1], f, out=tt)
            tt *= a[k, :i1 - i0, :j1 - j0]
        f += tt
    return None


def render_requests(pipes_items) -> list:
    """Frames of several cameras in one call: ``pipes_items`` a sequence of (DegradedRenderer,
    pts, frame_index); returns the frames (H, W, 3) uint8 in that order, each the pixels of
    ``pipe.render(pts, frame_index)``. Requests are grouped by renderer (up to ``batch_chunk`` frames of
    one renderer at a time) and rendered in chunks of up to :data:`CHUNK_FRAMES` frames of renderers with
    the same image geometry (:func:`_render_chunk`: one pass over all their dirty blocks, one JPEG round
    trip per quality)."""
    groups: dict = {}
    for n, (pipe, pts, k) in enumerate(pipes_items):
        groups.setdefault(id(pipe), (pipe, []))[1].append((n, pts, k))
    by_geom: dict = {}
    for pipe, reqs in groups.values():
        for c0 in range(0, len(reqs), pipe.batch_chunk):
            by_geom.setdefault((pipe.cam.scale, pipe.H, pipe.W), []).append((pipe, reqs[c0:c0 + pipe.batch_chunk]))
    result: list = [None] * len(pipes_items)
    for pieces in by_geom.values():
        c0 = 0
        while c0 < len(pieces):
            chunk, total, seen = [], 0, set()
            # (a renderer at most once in a chunk: its pieces would share its work slots)
            while c0 < len(pieces) and (not chunk or (total + len(pieces[c0][1]) <= CHUNK_FRAMES
                                                      and id(pieces[c0][0]) not in seen)):
                chunk.append(pieces[c0])
                seen.add(id(pieces[c0][0]))
                total += len(pieces[c0][1])
                c0 += 1
            pipe = chunk[0][0]
            out = np.empty((total, pipe.Hp, pipe.Wp, 3), np.uint8)
            _render_chunk([(p, [(pts, k) for _, pts, k in reqs]) for p, reqs in chunk], out)
            crop = (pipe.Hp, pipe.Wp) != (pipe.H, pipe.W)
            m = 0
            for _, reqs in chunk:
                for n, _, _ in reqs:
                    result[n] = out[m, :pipe.H, :pipe.W] if crop else out[m]
                    m += 1
    return result


CHUNK_FRAMES = 128  # frames of several renderers rendered together by render_requests
