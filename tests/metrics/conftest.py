import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def shared_dir() -> Path:
    return Path(os.environ.get("ALGT_SHARED", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def shared() -> Path:
    path = shared_dir()
    if not (path / "golden" / "public.json").is_file():
        pytest.skip(f"shared data not found at {path} (set ALGT_SHARED to the shared/ folder)")
    return path
