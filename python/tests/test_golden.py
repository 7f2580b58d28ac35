"""Every shipped blob's golden vectors, replayed through Python.

The golden files hold the integers the HIL harness checks the firmware against on each
Cortex-M target (tests/tests/hil*.rs), so equality here is equality with the device.
"""

import json
import zlib

import numpy as np
import pytest

import sf_gpi
from conftest import MODELS

BLOBS = sorted(MODELS.glob("*.golden.json"))


def pairs():
    return list(_pairs())


def _pairs():
    for g in BLOBS:
        yield pytest.param(MODELS / g.name.replace(".golden.json", ".sfb"), g, id=g.stem)


@pytest.mark.parametrize("blob,golden", pairs())
def test_golden_vectors(blob, golden):
    m = sf_gpi.Model.load(str(blob))
    gold = json.loads(golden.read_text())
    raw = blob.read_bytes()
    assert int.from_bytes(raw[-4:], "little") == gold["blob_crc"]
    assert zlib.crc32(raw[:-4]) == gold["blob_crc"]  # the stored CRC is the container's CRC-32
    tasks = [m.task(w) for w in gold["tasks"]]
    folded = [m.fold(t) for t in tasks]
    continuous = m.kind == "continuous"
    checked = 0
    for d in gold["decisions"]:
        obs = gold["observations"][d["obs"]]
        t, f = tasks[d["task"]], folded[d["task"]]
        if continuous:
            (x, y), p, q, eps = m.decide_continuous(obs, t)
            assert [[x, y], p, q, eps] == d["unfolded"], d
            (x, y), p, q, eps = m.decide_continuous_folded(obs, f)
            assert [[x, y], p, q, eps] == d["folded"], d
        else:
            assert list(m.gpi(obs, t)) == d["unfolded"], d
            assert list(m.gpi_folded(obs, f)) == d["folded"], d
        checked += 1
    assert checked == len(gold["tasks"]) * len(gold["observations"])


@pytest.mark.parametrize("name", ["reacher", "reacher-usfa"])
def test_batched_gpi_equals_golden(name):
    """gpi_batch over a NumPy array gives the golden integers, unfolded and folded."""
    m = sf_gpi.Model.load(str(MODELS / f"{name}.sfb"))
    gold = json.loads((MODELS / f"{name}.golden.json").read_text())
    obs = np.array(gold["observations"], dtype=np.int16)
    for ti, w in enumerate(gold["tasks"]):
        t = m.task(w)
        want = [d for d in gold["decisions"] if d["task"] == ti]
        want.sort(key=lambda d: d["obs"])
        for key, arg in (("unfolded", t), ("folded", m.fold(t))):
            a, p, q = m.gpi_batch(obs, arg)
            assert a.dtype == np.uint8 and q.dtype == np.int64
            got = [[int(x), int(y), int(z)] for x, y, z in zip(a, p, q)]
            assert got == [d[key] for d in want]


def test_q_values_argmax_is_gpi():
    """q_values of each policy, maximised in NumPy, gives gpi's action, policy and q."""
    m = sf_gpi.Model.load(str(MODELS / "reacher.sfb"))
    gold = json.loads((MODELS / "reacher.golden.json").read_text())
    obs = np.array(gold["observations"], dtype=np.int16)
    t = m.task(gold["tasks"][8])
    q = np.stack([m.q_values(j, obs, t) for j in range(m.policies)], axis=1)  # [N, P, A]
    assert q.shape == (len(obs), m.policies, m.actions)
    best = q.max(axis=1)  # [N, A]
    actions = best.argmax(axis=1)  # first maximum: lowest action
    for n, o in enumerate(gold["observations"]):
        a, p, qq = m.gpi(o, t)
        assert a == actions[n] and qq == best[n, a]
        assert p == int(np.argmax(q[n, :, a]))  # lowest policy among ties


def test_float_helpers_quantize_as_the_host():
    """task_from_f64 and observation_from_f64 give the raw integers the golden files hold."""
    m = sf_gpi.Model.load(str(MODELS / "reacher.sfb"))
    one = 1 << m.w_frac_bits
    w = [0.0] * 12
    w[6], w[0] = 1.0, -0.5
    assert m.task_from_f64(w).w == [-one // 2, 0, 0, 0, 0, 0, one, 0, 0, 0, 0, 0]
    scale = 1 << m.obs_frac_bits
    obs = [3742 / scale, -1666 / scale, 4091 / scale, -195 / scale, 247 / scale, -340 / scale]
    assert m.observation_from_f64(obs) == [3742, -1666, 4091, -195, 247, -340]
    # Rounds to nearest: a quarter LSB either way lands on the same integer.
    assert m.observation_from_f64([x + 0.25 / scale for x in obs]) == [3742, -1666, 4091, -195, 247, -340]


def test_properties_match_inspect(sf_train):
    """kind, dims, flash and RAM as `sf-train inspect --json` reports them for the same file."""
    import subprocess

    for name in ("reacher", "reacher-usfa", "reacher-continuous", "seed-example"):
        path = MODELS / f"{name}.sfb"
        out = subprocess.run([sf_train, "inspect", "--json", str(path)], capture_output=True, text=True, check=True)
        rep = json.loads(out.stdout)["files"][0]
        m = sf_gpi.Model.load(str(path))
        assert m.kind == rep["kind"]
        assert m.policies == rep["dims"]["policies"]
        assert m.actions == rep["dims"]["actions"]
        assert m.features == rep["dims"]["features"]
        assert m.flash_bytes == rep["flash_bytes"]
        assert m.ram_bytes == rep["ram_bytes"]
        assert m.macs_per_decision == rep["macs_per_decision"]["unfolded"]
        assert m.macs_per_decision_folded == rep["macs_per_decision"]["folded"]
