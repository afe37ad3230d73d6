import pytest


@pytest.fixture(scope="session")
def shared(shared):
    """The root ``shared`` fixture, and the golden values in it."""
    if not (shared / "golden" / "public.json").is_file():
        pytest.skip(f"golden values not found in {shared} (set ALGT_SHARED to the shared/ folder)")
    return shared
