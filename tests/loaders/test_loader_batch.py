"""loaders.batch: the packed batch's ragged tables are padded to the batch's largest and checked against
their declared dtypes and trailing shapes (``PACKED_RAGGED``)."""

from __future__ import annotations

import numpy as np
import pytest

from loaders.batch import BatchBuffers


def _row(V: int, S: int, T: int, motion_dtype=np.float32) -> dict[str, np.ndarray]:
    return {
        "inst_ids": np.arange(S - 2, dtype=np.int32),
        "motion": np.ones((V, S, 3, 4), motion_dtype),
        "motion_valid": np.ones((V, S), np.bool_),
        "track_pix": np.zeros((V, T), np.int32),
        "track_flow": np.ones((V, T, 3), np.float32),
    }


def test_ragged_tables_pad_to_the_largest_sample():
    buf = BatchBuffers(2, 2, 4, 4)
    buf.ragged[0] = _row(2, 4, 1)
    buf.ragged[1] = _row(2, 2, 3)
    out = buf.to_torch()
    assert out["motion"].shape == (2, 2, 4, 3, 4) and out["track_pix"].shape == (2, 2, 3)
    # padding: ids with int32 max, no track pixel (-1), motion rows beyond a sample's own are unknown
    assert out["inst_ids"][1].tolist() == [np.iinfo(np.int32).max] * 2
    assert out["track_pix"][0, :, 1:].eq(-1).all() and not out["motion_valid"][1, :, 2:].any()


def test_a_ragged_table_of_the_wrong_dtype_or_shape_is_refused():
    buf = BatchBuffers(1, 2, 4, 4)
    buf.ragged[0] = _row(2, 3, 1, motion_dtype=np.float64)
    with pytest.raises(TypeError, match=r"ragged motion of sample 0: float64"):
        buf.to_torch()
    buf.ragged[0] = _row(2, 3, 1) | {"track_flow": np.ones((2, 1, 2), np.float32)}
    with pytest.raises(TypeError, match=r"ragged track_flow of sample 0: .*expected float32 \(\.\.\., 3\)"):
        buf.to_torch()
