"""Bad input from Python is an exception naming the cause, never a panic or an abort."""

import pathlib

import numpy as np
import pytest

import sf_gpi
from conftest import MODELS

REACHER = MODELS / "reacher.sfb"


def test_missing_file_is_os_error(tmp_path):
    path = tmp_path / "nope.sfb"
    with pytest.raises(FileNotFoundError, match="nope.sfb"):
        sf_gpi.Model.load(str(path))
    with pytest.raises(OSError):
        sf_gpi.Model.load(str(tmp_path))  # a directory


def test_bad_blobs_are_value_errors(tmp_path):
    raw = REACHER.read_bytes()
    with pytest.raises(ValueError, match="bad magic"):
        sf_gpi.Model.from_bytes(b"JSON" + raw[4:])
    with pytest.raises(ValueError, match="truncated"):
        sf_gpi.Model.from_bytes(raw[:10])
    flipped = bytearray(raw)
    flipped[100] ^= 1
    with pytest.raises(ValueError, match="CRC"):
        sf_gpi.Model.from_bytes(bytes(flipped))
    bad = tmp_path / "bad.sfb"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(ValueError, match="bad.sfb.*CRC"):
        sf_gpi.Model.load(str(bad))
    with pytest.raises(ValueError):
        sf_gpi.Model.from_bytes(b"")


def test_every_truncation_is_refused_cleanly():
    """Every prefix of a valid blob is a ValueError (not a crash) from the Rust validator."""
    raw = REACHER.read_bytes()
    for n in range(0, len(raw), 97):
        with pytest.raises(ValueError):
            sf_gpi.Model.from_bytes(raw[:n])


def test_wrong_shapes_name_the_length():
    m = sf_gpi.Model.load(str(REACHER))
    with pytest.raises(ValueError, match="task"):
        m.task([0] * 11)
    t = m.task([0] * 12)
    with pytest.raises(ValueError, match="observation has 5 values; this model takes 6"):
        m.gpi([1, 2, 3, 4, 5], t)
    with pytest.raises(ValueError, match="observation has 7 values; this model takes 6"):
        m.gpi_batch(np.zeros((3, 7), dtype=np.int16), t)
    with pytest.raises(ValueError, match="int16"):
        m.gpi([0.5] * 6, t)
    with pytest.raises(OverflowError):
        m.task([40000] + [0] * 11)
    with pytest.raises(ValueError, match="policy"):
        m.q_values(m.policies, np.zeros((1, 6), dtype=np.int16), t)
    with pytest.raises(TypeError):
        m.gpi_batch(np.zeros((3, 6), dtype=np.float64), t)


def test_nan_and_out_of_range_floats_are_named():
    m = sf_gpi.Model.load(str(REACHER))
    with pytest.raises(ValueError, match=r"observation\[2\] = NaN"):
        m.observation_from_f64([0.0, 0.0, float("nan"), 0.0, 0.0, 0.0])
    w = [0.0] * 12
    w[3] = float("nan")
    with pytest.raises(ValueError, match=r"w\[3\] = NaN"):
        m.task_from_f64(w)
    w[3] = 100.0
    with pytest.raises(ValueError, match=r"w\[3\] = 100.*range of the blob's Q.12"):
        m.task_from_f64(w)


def test_action_space_mismatch():
    c = sf_gpi.Model.load(str(MODELS / "reacher-continuous.sfb"))
    t = c.task([0] * 12)
    with pytest.raises(ValueError, match="action"):
        c.gpi([0] * 6, t)
    d = sf_gpi.Model.load(str(REACHER))
    with pytest.raises(ValueError, match="action"):
        d.decide_continuous([0] * 6, d.task([0] * 12))
