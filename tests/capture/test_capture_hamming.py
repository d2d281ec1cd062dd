"""Extended Hamming (SECDED) labels: corrections and rejections with bits corrupted on purpose."""

import numpy as np
import pytest

from capture.hamming import DECODE_CORRECTED, DECODE_OK, DECODE_REJECTED, SecdedCode
from reflectance6d.errors import ShapeError


@pytest.mark.parametrize("n_labels,length", [(2, 4), (16, 8), (1089, 16), (12514, 20)])
def test_code_lengths(n_labels, length):
    # 12514 = labels of the shifted 8x8 grid on a 1024x768 projector (+1): 14 data bits + 5 + 1
    assert SecdedCode.for_labels(n_labels).length == length


def test_every_single_bit_error_is_corrected():
    code = SecdedCode(11)
    labels = np.arange(2**11)
    words = code.encode(labels)
    for pos in range(code.length):
        w = words.copy()
        w[:, pos] ^= True
        dec, status = code.decode(w)
        np.testing.assert_array_equal(dec, labels)
        assert np.all(status == DECODE_CORRECTED)
    dec, status = code.decode(words)
    np.testing.assert_array_equal(dec, labels)
    assert np.all(status == DECODE_OK)


def test_every_double_bit_error_is_rejected_not_mislabelled():
    code = SecdedCode(8)
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 256, 500)
    words = code.encode(labels)
    n = code.length
    for a in range(n):
        for b in range(a + 1, n):
            w = words.copy()
            w[:, a] ^= True
            w[:, b] ^= True
            dec, status = code.decode(w)
            assert np.all(status == DECODE_REJECTED)
            assert np.all(dec == -1)


def test_decode_validates_length_and_labels():
    code = SecdedCode(4)
    with pytest.raises(ShapeError, match="bits"):
        code.decode(np.zeros((3, code.length + 1), bool))
    with pytest.raises(ShapeError, match="labels span"):
        code.encode(np.array([16]))
