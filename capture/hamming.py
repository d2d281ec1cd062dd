"""Extended Hamming (SECDED) codes for block labels of the fixed pattern scan.

The seed (Section 3.1) spells every projector block's label out bit by bit and adds
Hamming error-correcting bits so that single-bit errors from noise are corrected. We use
the *extended* Hamming code: ``r`` parity bits at the power-of-two positions of a
classic Hamming code plus one overall parity bit. It corrects any single-bit error and
detects (and rejects) any double-bit error instead of mislabelling the pixel.

Codeword layout, ``n = m + r + 1`` bits for ``m`` data bits: index 0 is the overall
parity; indices ``1 .. m + r`` are the classic Hamming positions, parity bits at
``1, 2, 4, ...`` and data bits, least significant first, at the others.

All functions are vectorised over leading dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ShapeError

__all__ = ["SecdedCode", "DECODE_OK", "DECODE_CORRECTED", "DECODE_REJECTED"]

#: status values returned by :meth:`SecdedCode.decode`
DECODE_OK = 0
DECODE_CORRECTED = 1
DECODE_REJECTED = 2


@dataclass(frozen=True)
class SecdedCode:
    """An extended Hamming code carrying ``data_bits`` bits.

    data_bits : m >= 1; parity_bits r is the smallest with 2**r >= m + r + 1.
    """

    data_bits: int

    def __post_init__(self) -> None:
        if not 1 <= int(self.data_bits) <= 57:
            raise ShapeError(f"data_bits={self.data_bits} must be within 1..57 (codeword <= 64 bits)")

    @classmethod
    def for_labels(cls, n_labels: int) -> "SecdedCode":
        """The shortest code whose data bits hold labels ``0 .. n_labels - 1``."""
        if n_labels < 1:
            raise ShapeError(f"n_labels={n_labels} must be >= 1")
        return cls(max(1, int(np.ceil(np.log2(n_labels))) if n_labels > 1 else 1))

    @property
    def parity_bits(self) -> int:
        m = int(self.data_bits)
        r = 1
        while 2**r < m + r + 1:
            r += 1
        return r

    @property
    def length(self) -> int:
        """Codeword length n = m + r + 1 bits."""
        return int(self.data_bits) + self.parity_bits + 1

    def _data_positions(self) -> np.ndarray:
        n1 = int(self.data_bits) + self.parity_bits
        pos = np.arange(1, n1 + 1)
        return pos[(pos & (pos - 1)) != 0]  # not a power of two

    def encode(self, labels: np.ndarray) -> np.ndarray:
        """labels (...,) ints in [0, 2**m) → codewords (..., n) bool."""
        lab = np.asarray(labels, np.int64)
        m = int(self.data_bits)
        if lab.size and (lab.min() < 0 or lab.max() >= 2**m):
            raise ShapeError(f"labels span {lab.min()}..{lab.max()}, code holds 0..{2**m - 1}")
        n1 = m + self.parity_bits
        word = np.zeros(lab.shape + (n1 + 1,), bool)
        data = (lab[..., None] >> np.arange(m)) & 1
        word[..., self._data_positions()] = data.astype(bool)
        positions = np.arange(n1 + 1)
        for k in range(self.parity_bits):
            p = 1 << k
            covered = (positions & p) != 0
            covered[p] = False
            word[..., p] = np.bitwise_xor.reduce(word[..., covered], axis=-1)
        word[..., 0] = np.bitwise_xor.reduce(word[..., 1:], axis=-1)
        return word

    def decode(self, words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decode received codewords.

        words : (..., n) bool (or 0/1 ints)
        returns (labels (...,) int64, status (...,) int8): status DECODE_OK (no error),
        DECODE_CORRECTED (one bit flipped and repaired) or DECODE_REJECTED (an
        even number >= 2 of errors detected, or a syndrome pointing outside the word);
        rejected words get label -1.
        """
        w = np.asarray(words).astype(bool)
        n = self.length
        if w.shape[-1] != n:
            raise ShapeError(f"codewords have {w.shape[-1]} bits, this code has {n}")
        positions = np.arange(n)
        syndrome = np.zeros(w.shape[:-1], np.int64)
        for k in range(self.parity_bits):
            p = 1 << k
            covered = (positions & p) != 0
            syndrome |= np.bitwise_xor.reduce(w[..., covered], axis=-1).astype(np.int64) << k
        overall = np.bitwise_xor.reduce(w, axis=-1)
        status = np.full(w.shape[:-1], DECODE_OK, np.int8)
        single = overall  # odd number of flips: assume one, at `syndrome` (0 = the overall bit)
        double = ~overall & (syndrome != 0)
        bad_pos = single & (syndrome >= n)
        fixed = w.copy()
        fix = single & ~bad_pos & (syndrome > 0)
        idx = np.nonzero(fix)
        fixed[idx + (syndrome[fix],)] ^= True
        status[single] = DECODE_CORRECTED
        status[double | bad_pos] = DECODE_REJECTED
        data = fixed[..., self._data_positions()].astype(np.int64)
        labels = np.sum(data << np.arange(int(self.data_bits)), axis=-1)
        labels = np.where(status == DECODE_REJECTED, -1, labels)
        return labels, status
