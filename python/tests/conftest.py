import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def emrl_cli():
    """The emrl command: $EMRL_CLI, else target/release/emrl (built by cargo if missing)."""
    path = os.environ.get("EMRL_CLI")
    if path:
        return [path]
    exe = ROOT / "target" / "release" / "emrl"
    if not exe.exists():
        subprocess.run(
            ["cargo", "build", "--release", "--locked", "--bin", "emrl"],
            cwd=ROOT,
            check=True,
        )
    return [str(exe)]
