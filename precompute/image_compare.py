"""Image comparison against a reference render (docs/validation.md): mean colour per channel over a mask,
4x4-block relative RMSE (per-pixel differences of two path-traced images are mostly noise; blocks keep
the structure), and ratio images (the visibility, the multiple-scattering gain) at block level.  Images
are (H, W, >= 3) premultiplied linear RGB(A); masks (H, W) bool."""
from __future__ import annotations

import numpy as np

BLOCK = 4


def mean_ratio(image, reference, mask):
    """Per channel (3,): mean RGB of ``image`` over the mask / that of the reference."""
    return image[mask, :3].mean(axis=0) / np.maximum(reference[mask, :3].mean(axis=0), 1e-12)


def _blocked(a, block):
    h, w = (s // block * block for s in a.shape[:2])
    return a[:h, :w].reshape(h // block, block, w // block, block, *a.shape[2:])


def block_sums(image, mask, block=BLOCK):
    """(B, 3) RGB sums of the blocks whose pixels are all in the mask."""
    full = _blocked(mask, block).all(axis=(1, 3))
    return _blocked(image[..., :3], block).sum(axis=(1, 3))[full]


def block_rmse(image, reference, mask, block=BLOCK):
    """RMS of the block-sum differences over the mean reference block (nan without a full block)."""
    a, b = block_sums(image, mask, block), block_sums(reference, mask, block)
    if len(b) == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.square(a - b))) / max(float(np.mean(b)), 1e-12))


def block_ratio(numerator, denominator, mask, block=BLOCK):
    """(H / block, W / block): per block, summed RGB of numerator / of denominator; 0 off the mask."""
    full = _blocked(mask, block).all(axis=(1, 3))
    num, den = (_blocked(x[..., :3].sum(-1), block).sum(axis=(1, 3)) for x in (numerator, denominator))
    return np.where(full, num / np.maximum(den, 1e-12), 0.0)
