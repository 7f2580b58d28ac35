"""``sf_gpi.export``: a shared-trunk ψ network to a blob, by sf-train's own PTQ."""

from __future__ import annotations

import os
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np

from . import _sf_gpi

Weights = Union[Mapping[str, Any], str, "os.PathLike[str]"]


def _as_f32(name: str, t: Any) -> np.ndarray:
    """A tensor (torch, NumPy, list) as a C-contiguous float32 array, moved off any device."""
    if hasattr(t, "detach"):  # a torch.Tensor, without importing torch
        t = t.detach().cpu().float().numpy()
    try:
        return np.ascontiguousarray(np.asarray(t, dtype=np.float32))
    except (TypeError, ValueError) as e:
        raise ValueError(f"tensor {name}: not an array of numbers ({e})") from None


def export(
    weights: Weights,
    *,
    out: Union[str, "os.PathLike[str]"],
    layout: str = "sfnet",
    calib_obs: Optional[Any] = None,
    head_bits: int = 8,
    tasks: Optional[Sequence[Sequence[float]]] = None,
    policies: Optional[int] = None,
    gamma: float = 0.9,
    w_frac_bits: int = 12,
    calib: int = 4096,
    seed: int = 0,
    held_out: int = 2048,
    episodes: int = 16,
    golden: Optional[Union[str, "os.PathLike[str]"]] = None,
    golden_obs: int = 32,
    report: bool = True,
) -> dict:
    """Quantizes a reacher ψ network into an int8 sf-infer blob written to ``out``.

    ``weights`` is one of:

    - a PyTorch ``state_dict`` (or any mapping of names to arrays);
    - a ``.safetensors`` file;
    - an ``sf-train`` checkpoint or run directory (then ``layout``, ``tasks``, ``policies`` and
      ``gamma`` come from its ``meta.json``, exactly as ``sf-train reacher export --run``).

    ``layout`` names the tensors (shapes ``[out, in]`` as ``torch.nn.Linear``; ``h`` the last
    hidden width, A = 9 actions, d = 12 features, P policies):

    - ``"sfnet"``: ``trunk.{2l}.weight``/``.bias`` (a ``Sequential`` of Linear and ReLU) and one
      head ``heads.weight [P·A·d, h]``, ``heads.bias [P·A·d]``, ψ_j(s, a)_k at row
      ``(j·A + a)·d + k`` — the ``SfNet`` of ``python/examples/torch_sfdqn.py``;
    - ``"sf-train"``: sf-train's checkpoint names ``trunk0.{l}.weight``/``.bias`` and
      ``head{j}.weight [A·d, h]``, ``head{j}.bias [A·d]``.

    ``tasks`` are the source tasks w_j, one per policy (default: one-hot on the reacher's
    training targets 0, 1, 2, …), used by the calibration rollouts and the report.
    ``calib_obs`` (``[N, 6]`` floats) replaces the calibration rollouts (default: ``calib``
    states of ε-greedy GPI rollouts on the training tasks, as the CLI). ``head_bits`` is 8 or
    16; ``golden`` also writes golden vectors for the HIL harness.

    Returns the report ``sf-train reacher export --json`` prints (``eps_calib``,
    ``action_agreement``, ``certified_agreement``, ``return_ratio``, …, plus ``scheme`` and
    ``blob``); with ``report=False`` only ``scheme`` and ``blob``. A missing tensor or a wrong
    shape is a ``ValueError`` naming the tensor and the expected shape; nothing is written
    unless everything succeeded, and only the files named by ``out`` and ``golden``.
    """
    common = dict(
        out=os.fspath(out),
        calib_obs=None if calib_obs is None else np.ascontiguousarray(np.asarray(calib_obs, dtype=np.float64)),
        head_bits=head_bits,
        w_frac_bits=w_frac_bits,
        calib=calib,
        seed=seed,
        held_out=held_out,
        episodes=episodes,
        golden=None if golden is None else os.fspath(golden),
        golden_obs=golden_obs,
        report=report,
    )
    if isinstance(weights, Mapping):
        tensors = {str(k): _as_f32(str(k), v) for k, v in weights.items()}
        return _sf_gpi.export_tensors(
            tensors, layout=layout, policies=policies, tasks=tasks, gamma=gamma, **common
        )
    path = os.fspath(weights)
    if os.path.isdir(path):
        return _sf_gpi.export_checkpoint(path, **common)
    return _sf_gpi.export_tensors(path, layout=layout, policies=policies, tasks=tasks, gamma=gamma, **common)
