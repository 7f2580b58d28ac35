"""sf_gpi.export against `sf-train reacher export`: the same Rust PTQ, so the same blob bytes
and the same report, from a checkpoint directory, a state dict in either layout, or a
safetensors file."""

import json
import subprocess

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

import sf_gpi
from conftest import MODELS

CKPT = MODELS / "reacher-ckpt"
SMALL = dict(calib=512, held_out=256, episodes=2)


@pytest.fixture(scope="module")
def cli(sf_train, tmp_path_factory):
    """The CLI's blob and report with the small budget."""
    out = tmp_path_factory.mktemp("cli") / "cli.sfb"
    r = subprocess.run(
        [sf_train, "reacher", "export", "--run", str(CKPT), "--out", str(out), "--calib", "512",
         "--held-out", "256", "--episodes", "2", "--json"],
        capture_output=True, text=True, check=True,
    )
    return out.read_bytes(), json.loads(r.stdout)


def same_report(a, b):
    a, b = dict(a), dict(b)
    assert a.pop("blob")["bytes"] == b.pop("blob")["bytes"]
    assert a == b


def sf_train_state():
    return load_file(str(CKPT / "online.safetensors"))


def sfnet_state(sd):
    """The same weights in the names of the PyTorch SfNet (one Linear for every head)."""
    out = {}
    layers = sorted({int(k.split(".")[1]) for k in sd if k.startswith("trunk0.")})
    for l in layers:
        out[f"trunk.{2 * l}.weight"] = sd[f"trunk0.{l}.weight"]
        out[f"trunk.{2 * l}.bias"] = sd[f"trunk0.{l}.bias"]
    heads = sorted(int(k[4:].split(".")[0]) for k in sd if k.startswith("head") and k.endswith(".weight"))
    out["heads.weight"] = np.concatenate([sd[f"head{j}.weight"] for j in heads])
    out["heads.bias"] = np.concatenate([sd[f"head{j}.bias"] for j in heads])
    return out


def meta_tasks():
    return json.loads((CKPT / "meta.json").read_text())["tasks"]


def test_checkpoint_dir_is_the_cli(cli, tmp_path):
    blob, report = cli
    out = tmp_path / "py.sfb"
    r = sf_gpi.export(str(CKPT), out=out, **SMALL)
    assert out.read_bytes() == blob
    same_report(r, report)
    assert {"eps_calib", "action_agreement", "certified_agreement", "return_ratio"} <= r.keys()


@pytest.mark.parametrize("layout", ["sf-train", "sfnet"])
def test_state_dict_is_the_cli(cli, tmp_path, layout):
    blob, report = cli
    sd = sf_train_state()
    if layout == "sfnet":
        sd = sfnet_state(sd)
    out = tmp_path / "py.sfb"
    r = sf_gpi.export(sd, layout=layout, tasks=meta_tasks(), out=out, **SMALL)
    assert out.read_bytes() == blob
    same_report(r, report)


def test_torch_state_dict_and_safetensors_file(cli, tmp_path):
    torch = pytest.importorskip("torch")
    blob, _ = cli
    sd = {k: torch.from_numpy(v.copy()) for k, v in sfnet_state(sf_train_state()).items()}
    out = tmp_path / "torch.sfb"
    sf_gpi.export(sd, out=out, tasks=meta_tasks(), report=False, calib=512)
    assert out.read_bytes() == blob
    st = tmp_path / "net.safetensors"
    save_file({k: v.numpy() for k, v in sd.items()}, str(st))
    out2 = tmp_path / "file.sfb"
    r = sf_gpi.export(st, out=out2, tasks=meta_tasks(), report=False, calib=512)
    assert out2.read_bytes() == blob
    assert set(r) == {"scheme", "blob"}


def test_calib_obs_and_head_bits(tmp_path):
    """Given calibration states and 16-bit heads give a valid mlp16 blob whose ε_calib is
    measured on exactly those states."""
    rng = np.random.default_rng(0)
    th = rng.uniform(-np.pi, np.pi, size=(300, 2))
    obs = np.column_stack([np.cos(th[:, 0]), np.sin(th[:, 0]), np.cos(th[:, 1]), np.sin(th[:, 1]),
                           rng.normal(0, 1, size=(300, 2))])
    out = tmp_path / "h16.sfb"
    r = sf_gpi.export(sf_train_state(), layout="sf-train", tasks=meta_tasks(), out=out, calib_obs=obs,
                      head_bits=16, held_out=256, episodes=2)
    m = sf_gpi.Model.load(str(out))
    assert m.kind == "mlp16"
    assert r["scheme"]["calib_states"] == 300
    assert r["eps_calib"] > 0


def test_bad_weights_name_the_tensor(tmp_path):
    sd = sf_train_state()
    out = tmp_path / "x.sfb"
    bad = dict(sd)
    del bad["trunk0.1.bias"]
    with pytest.raises(ValueError, match=r"missing tensor trunk0.1.bias \(expected shape \[64\]\)"):
        sf_gpi.export(bad, layout="sf-train", out=out, report=False)
    bad = dict(sd)
    bad["head2.weight"] = bad["head2.weight"][:, :10]
    with pytest.raises(ValueError, match=r"tensor head2.weight has shape \[108, 10\]; expected \[108, 64\]"):
        sf_gpi.export(bad, layout="sf-train", out=out, report=False)
    bad = dict(sd)
    bad["trunk0.0.weight"] = bad["trunk0.0.weight"].copy()
    bad["trunk0.0.weight"][3, 2] = np.nan
    with pytest.raises(ValueError, match="trunk0.0.weight has a value that is NaN"):
        sf_gpi.export(bad, layout="sf-train", out=out, report=False)
    with pytest.raises(ValueError, match=r"missing tensor trunk.0.weight"):
        sf_gpi.export(sd, layout="sfnet", out=out, report=False)
    with pytest.raises(ValueError, match="layout"):
        sf_gpi.export(sd, layout="keras", out=out, report=False)
    with pytest.raises(ValueError, match="head_bits=7"):
        sf_gpi.export(sd, layout="sf-train", out=out, head_bits=7)
    with pytest.raises(ValueError, match=r"calib_obs has shape \[5, 4\]"):
        sf_gpi.export(sd, layout="sf-train", out=out, calib_obs=np.zeros((5, 4)))
    with pytest.raises(FileNotFoundError):
        sf_gpi.export(tmp_path / "none.safetensors", out=out)
    with pytest.raises(ValueError, match="out"):
        sf_gpi.export(sd, layout="sf-train", out=tmp_path, report=False)  # a directory
    assert not out.exists()  # nothing written by any failure
