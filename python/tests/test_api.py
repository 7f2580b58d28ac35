"""Every public name of sf_gpi has a docstring, and the stubs name every extension class."""

import inspect
import pathlib

import sf_gpi
import sf_gpi._sf_gpi as ext
import sf_gpi.envs as envs


def public(obj):
    return [n for n in dir(obj) if not n.startswith("_")]


def test_every_public_name_is_documented():
    missing = []
    for mod in (sf_gpi, envs):
        if not (mod.__doc__ or "").strip():
            missing.append(mod.__name__)
    for cls in (sf_gpi.Model, sf_gpi.Task, sf_gpi.FoldedTask, ext.ReacherSim, ext.ReacherBatch, ext.TabularSim,
                envs.ReacherEnv, envs.ReacherContinuousEnv, envs.TabularEnv, envs.ReacherVectorEnv):
        if not (cls.__doc__ or "").strip():
            missing.append(cls.__name__)
        own = cls.__dict__
        for name in public(cls):
            if name in own and not (getattr(cls, name).__doc__ or "").strip():
                missing.append(f"{cls.__name__}.{name}")
    for f in (sf_gpi.export, envs.register):
        if not (f.__doc__ or "").strip():
            missing.append(f.__name__)
    assert missing == []
    assert "bit" in inspect.getdoc(sf_gpi.Model) or "device" in inspect.getdoc(sf_gpi.Model)


def test_stubs_cover_the_extension():
    pkg = pathlib.Path(sf_gpi.__file__).parent
    assert (pkg / "py.typed").exists()
    stub = (pkg / "_sf_gpi.pyi").read_text()
    for name in public(ext):
        assert (f"class {name}" in stub) or (f"def {name}" in stub), name
    for name in public(sf_gpi.Model):
        assert f"def {name}(" in stub, f"Model.{name}"
