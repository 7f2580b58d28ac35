"""Shared paths for the sf_gpi tests: the repository's shipped blobs and their golden vectors."""

import os
import pathlib
import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"


def sf_train_bin():
    """The sf-train CLI the tests compare against: $SF_TRAIN, else target/release/sf-train."""
    env = os.environ.get("SF_TRAIN")
    if env:
        return env
    for p in (ROOT / "target" / "release" / "sf-train", ROOT / "target" / "debug" / "sf-train"):
        if p.exists():
            return str(p)
    return shutil.which("sf-train")


@pytest.fixture(scope="session")
def sf_train():
    path = sf_train_bin()
    if path is None:
        pytest.fail("no sf-train binary: build it (cargo build --release -p sf-train) or set SF_TRAIN")
    return path
