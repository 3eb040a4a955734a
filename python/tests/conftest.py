"""Shared fixtures: the repository's fixture files and the Rust command line, which the
tests compare the wheel against (CI builds it before pytest runs)."""

import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
DEFAULT_MODEL = ROOT / "models" / "default" / "model.safetensors"


def cli_path() -> pathlib.Path:
    """The `oswm` binary: $OSWM_CLI, else the workspace's release build."""
    env = os.environ.get("OSWM_CLI")
    path = pathlib.Path(env) if env else ROOT / "target" / "release" / "oswm"
    if not path.is_file():
        pytest.fail(f"the oswm CLI is not at {path}: run `cargo build --release` or set OSWM_CLI")
    return path


@pytest.fixture(scope="session")
def cli():
    path = cli_path()

    def run(*args: str) -> str:
        done = subprocess.run([str(path), *args], capture_output=True, text=True)
        if done.returncode != 0:
            raise AssertionError(f"oswm {' '.join(args)} failed: {done.stderr}")
        return done.stdout

    return run


def load_csv(path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float32, ndmin=2)


@pytest.fixture(scope="session")
def fixture_context():
    """The fixture context (3 state dims, 1 continuous action) as Context arguments."""
    c = load_csv(FIXTURES / "context.csv")
    return c[:, :3], c[:, 3:4], c[:, 4:7], c[:, 7]


@pytest.fixture(scope="session")
def fixture_queries():
    q = load_csv(FIXTURES / "queries.csv")
    return q[:, :3], q[:, 3:4]
