"""sf_gpi: successor features and GPI from Python.

- ``Model``: a blob (``.sfb``) validated and run by the Rust crate ``sf-infer``, the code the
  firmware runs, so every integer equals the device's.
- ``sf_gpi.envs``: the reacher (discrete and continuous) and tabular MDPs as Gymnasium
  environments, registered on import as ``sf_gpi/Reacher-v0``,
  ``sf_gpi/ReacherContinuous-v0`` and ``sf_gpi/Tabular-v0``.
- ``export``: a PyTorch ``state_dict`` (or a safetensors file, or an sf-train checkpoint)
  quantized into a blob by sf-train's own post-training quantization, with its report.
"""

from . import envs
from ._sf_gpi import FoldedTask, Model, Task
from .export import export

envs.register()

__all__ = ["Model", "Task", "FoldedTask", "envs", "export"]
