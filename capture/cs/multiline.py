"""Pseudo-single-pixel projection by multiline projection (seed 002, Section 3.1).

Step 1, per direction (horizontal strips H, vertical strips V) and per camera pixel:
the response ``H_m(x, y)`` to every strip ``m``. An image lights ``z`` strips at once,
so its lit camera pixels (the binarised image) are split between the strips:

- ``assign="kmeans"`` (the seed): the lit pixels of an image are clustered into ``z``
  groups by k-means, and the groups are matched to the strips in order. The
  clustering is one-dimensional, along the camera direction in which the strips
  advance (the shift that aligns the lit masks of consecutive images): 2-D k-means
  on long parallel bands tends to cut them crosswise instead. Pixels where two groups touch
  (8-neighbours with different labels) may belong to either strip and count as
  candidates of all the image's strips.
- ``assign="candidates"``: every lit pixel is a candidate of all ``z`` strips; the
  least squares on the Bernoulli measurements sorts them out.
- ``assign="ranked"``: k-means as above, and the image's other strips stay
  candidates with a response weighted by ``RANKED_WEIGHT``, so their crossings fill
  the initial support only after all the k-means ones (where k-means was wrong,
  e.g. behind refracting glass, the least squares still finds the right strip).

Step 2, :func:`initial_support`: the pseudo-single-pixel image of strip crossing
``(m, n)`` is ``A_{m,n} = sqrt(H_m · V_n)`` where both are lit, 0 elsewhere (seed
eq. 2). A camera pixel's initial support ``I_ini`` is the projector pixels of its
crossings with the largest ``A``, at most ``max_pixels`` of them; ``A / w²`` is the
matching per-pixel coarse transport value (the crossing's response spread over its
``w × w`` pixels).
"""

from __future__ import annotations

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError

from .patterns import MultilineLayout

__all__ = ["strip_responses", "initial_support", "coarse_values", "ASSIGN_MODES", "RANKED_WEIGHT"]

ASSIGN_MODES = ("kmeans", "candidates", "ranked")

#: in "ranked" mode a pixel's response counts with this weight for the strips k-means
#: did not give it, so those crossings rank after all the k-means ones
RANKED_WEIGHT = 1e-3


def strip_responses(
    images: np.ndarray,
    layout: MultilineLayout,
    direction: int,
    camera_shape: tuple[int, int],
    *,
    threshold: float = 0.0,
    relative_threshold: float = 0.1,
    assign: str = "kmeans",
    rng: np.random.Generator | int | None = 0,
) -> np.ndarray:
    """Per-pixel response to every strip of one direction.

    images : (n_images, Hc·Wc) float, the direction's multiline images (channel mean)
    direction : 0 = horizontal strips, 1 = vertical strips
    threshold : absolute binarisation threshold (linear units, e.g. 3 σ of the noise)
    relative_threshold : a pixel is lit in an image when its value exceeds
        ``max(threshold, relative_threshold · its peak over the direction's images)``
    returns (Hc·Wc, n_strips) float32: the response where lit, else 0
    """
    if direction not in (0, 1):
        raise ConfigError(f"direction={direction}; expected 0 (horizontal) or 1 (vertical)")
    if assign not in ASSIGN_MODES:
        raise ConfigError(f"assign={assign!r}; expected one of {ASSIGN_MODES}")
    imgs = np.asarray(images, np.float64)
    n_img = layout.n_images[direction]
    hc, wc = camera_shape
    if imgs.shape != (n_img, hc * wc):
        raise ShapeError(f"multiline images have shape {imgs.shape}, expected ({n_img}, {hc * wc})")
    if not np.all(np.isfinite(imgs)):
        raise ShapeError("multiline images contain NaN or infinite values")
    if threshold < 0 or not 0 <= relative_threshold < 1:
        raise ConfigError(
            f"threshold={threshold} must be >= 0 and relative_threshold={relative_threshold} within [0, 1)"
        )
    peak = imgs.max(axis=0)
    thr = np.maximum(threshold, relative_threshold * peak)
    lit = imgs > thr[None, :]  # strict: a lit value is always > 0
    n_strips = layout.n_strips[direction]
    out = np.zeros((hc * wc, n_strips), np.float32)
    if layout.lines == 1 or assign == "candidates":
        for k in range(n_img):
            pix = np.flatnonzero(lit[k])
            for s in layout.strips_of_image(direction, k):
                out[pix, s] = imgs[k, pix]
        return out
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    lit_pix = [np.flatnonzero(lit[k]) for k in range(n_img)]
    hp, wp = layout.projector_shape
    radius = int(np.ceil(2 * layout.width * max(hc / hp, wc / wp))) + 2  # a strip's width in the camera, twice
    axis = _advance_direction(lit_pix, (hc, wc), radius)
    for k, pix in enumerate(lit_pix):
        strips = layout.strips_of_image(direction, k)
        cl = _cluster(pix, len(strips), (hc, wc), axis, rng)
        if cl is None:  # too few pixels or no separate bands: candidates of all strips
            for s in strips:
                out[pix, s] = imgs[k, pix]
            continue
        labels, touching = cl
        for c, s in enumerate(strips):
            if assign == "ranked":
                other = pix[labels != c]
                out[other, s] = RANKED_WEIGHT * imgs[k, other]
            sel = pix[labels == c]
            out[sel, s] = imgs[k, sel]
        amb = pix[touching]
        for s in strips:  # where bands meet, a pixel stays a candidate of every strip
            out[amb, s] = imgs[k, amb]
    return out


def _advance_direction(lit_pix: list[np.ndarray], shape, radius: int) -> np.ndarray:
    """Unit camera direction (dy, dx) in which the strips advance as the image index grows.

    Image ``k + 1`` lights the strips next to those of image ``k``, so its lit mask is
    image ``k``'s shifted by one strip: the shift that best aligns consecutive masks
    (the peak of their cross-correlation within ``radius`` camera pixels, computed
    by FFT) is the advance per strip. The shifts of all consecutive pairs are summed,
    weighted by their peaks. (Their lit-pixel centroids are no guide: when a strip of
    one group leaves the view, the centroid jumps backwards.)
    """
    hc, wc = shape
    ph, pw = hc + radius, wc + radius
    dy, dx = np.meshgrid(np.arange(-radius, radius + 1), np.arange(-radius, radius + 1), indexing="ij")
    window = (dy != 0) | (dx != 0)
    total = np.zeros(2)
    prev = None
    for pix in lit_pix:
        mask = np.zeros((hc, wc))
        mask.flat[pix] = 1.0
        spec = np.fft.rfft2(mask, s=(ph, pw))
        if prev is not None and pix.size:
            corr = np.fft.irfft2(np.conj(prev) * spec, s=(ph, pw))  # corr[s] = Σ prev(p) · mask(p + s)
            win = corr[dy % ph, dx % pw] * window
            i = np.unravel_index(np.argmax(win), win.shape)
            if win[i] > 0:
                total += win[i] * np.array([dy[i], dx[i]], np.float64)
        prev = spec if pix.size else None
    n = np.linalg.norm(total)
    return total / n if n > 0 else np.array([1.0, 0.0])


_MIN_GAP = 1.5  # camera pixels along the advance direction between two bands


def _cluster(pix: np.ndarray, z: int, shape, axis: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray] | None:
    """Split the lit pixels of one image into its z strips.

    k-means of the pixels' positions along the advance direction ``axis`` into z
    groups, numbered in ascending order along it (strip order). returns
    (labels (N,) in 0..z−1, touching (N,) bool) or None when there are too few
    pixels, a group came out empty, or two groups are not separated by a gap of
    ``_MIN_GAP`` camera pixels along the axis (one band cut in two: a strip of the
    image is out of view or hidden, and which one is left is ambiguous). ``touching`` marks pixels with an 8-neighbour
    in another group: where two bands meet a pixel may belong to either strip.
    """
    from scipy.cluster.vq import kmeans2

    if z == 1:
        return np.zeros(pix.size, np.int64), np.zeros(pix.size, bool)
    if pix.size < 2 * z:
        return None
    hc, wc = shape
    py, px = np.divmod(pix, wc)
    t = py * axis[0] + px * axis[1]
    centroids, labels = kmeans2(t[:, None].astype(np.float64), z, minit="++", seed=rng)
    if np.unique(labels).size < z:
        return None
    rank = np.argsort(np.argsort(centroids[:, 0]))
    labels = rank[labels]
    # groups must be separate bands: a gap along the axis between neighbours in order
    # (one visible band split in two by k-means has none — then the image is ambiguous)
    lo = np.array([t[labels == c].min() for c in range(z)])
    hi = np.array([t[labels == c].max() for c in range(z)])
    if np.any(lo[1:] - hi[:-1] < _MIN_GAP):
        return None
    lab = np.full((hc + 2, wc + 2), -1, np.int64)  # padded label image
    lab[py + 1, px + 1] = labels
    touching = np.zeros(pix.size, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            nb = lab[py + 1 + dy, px + 1 + dx]
            touching |= (nb >= 0) & (nb != labels)
    return labels, touching


def _crossings(h: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(B, n_h · n_v) float64 ``sqrt(H_m V_n)``, 0 where either strip is unlit."""
    h = np.maximum(np.asarray(h, np.float64), 0.0)
    v = np.maximum(np.asarray(v, np.float64), 0.0)
    return np.sqrt(h[:, :, None] * v[:, None, :]).reshape(h.shape[0], -1)


def initial_support(h: np.ndarray, v: np.ndarray, layout: MultilineLayout, *, max_pixels: int = 50) -> np.ndarray:
    """Initial support ``I_ini`` of every row from its strip responses.

    h : (B, n_h), v : (B, n_v) strip responses (0 = unlit), from :func:`strip_responses`
    returns (B, K0) int64 projector pixels ordered by decreasing ``A``, −1 padded,
    with ``K0 ≤ max_pixels``

    Only the ``nb = ceil(max_pixels / w²)`` largest responses of each direction can
    form the ``nb`` largest crossings (a product is in the top ``nb`` only if both
    factors are), so ``nb²`` crossings per row are ranked instead of ``n_h · n_v``.
    """
    if max_pixels < 0:
        raise ConfigError(f"max_pixels={max_pixels} must be >= 0")
    h = np.maximum(np.asarray(h, np.float64), 0.0)
    v = np.maximum(np.asarray(v, np.float64), 0.0)
    B, n_h = h.shape
    n_v = v.shape[1]
    if (n_h, n_v) != layout.n_strips or v.shape[0] != B:
        raise ShapeError(f"strip responses {h.shape}, {v.shape} do not match the layout's strips {layout.n_strips}")
    w2 = layout.width * layout.width
    if max_pixels == 0 or B == 0:
        return np.full((B, 0), -1, np.int64)
    nb = max(1, -(-max_pixels // w2))
    rows = np.arange(B)[:, None]

    def top(x: np.ndarray, k: int) -> np.ndarray:
        n = x.shape[1]
        if k >= n:
            return np.broadcast_to(np.arange(n), (B, n))
        return np.argpartition(x, n - k, axis=1)[:, n - k :]

    hi = top(h, nb)
    vi = top(v, nb)
    a = np.sqrt(h[rows, hi][:, :, None] * v[rows, vi][:, None, :]).reshape(B, -1)
    block = (hi[:, :, None] * n_v + vi[:, None, :]).reshape(B, -1)
    best = top(a, nb)
    order = np.argsort(-a[rows, best], axis=1, kind="stable")
    best = best[rows, order]
    lit = a[rows, best] > 0
    pix = layout.block_pixels()[block[rows, best]]  # (B, nb', w²)
    pix = np.where(lit[:, :, None], pix, -1).reshape(B, -1)
    keep = np.argsort(pix < 0, axis=1, kind="stable")
    pix = np.take_along_axis(pix, keep, axis=1)[:, :max_pixels]
    used = int(np.max(np.count_nonzero(pix >= 0, axis=1), initial=0))
    return pix[:, :used]


def coarse_values(h: np.ndarray, v: np.ndarray, layout: MultilineLayout, support: np.ndarray) -> np.ndarray:
    """Coarse transport values ``A / w²`` at the pixels of a support.

    support : (B, K) int64 projector pixels, −1 padded → (B, K) float64 (0 at padding)
    """
    a = _crossings(h, v)
    wp = layout.projector_shape[1]
    w = layout.width
    nv = layout.n_strips[1]
    safe = np.where(support >= 0, support, 0)
    block = (safe // wp // w) * nv + (safe % wp) // w
    vals = np.take_along_axis(a, block, axis=1) / (w * w)
    return np.where(support >= 0, vals, 0.0)
