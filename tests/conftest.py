from pathlib import Path

import pytest

SHARED_ROBOTS = Path(__file__).resolve().parents[2] / "shared" / "robots"


@pytest.fixture(scope="session")
def shared_robots() -> Path:
    """Vendor-derived reference descriptions (../shared/robots); tests skip without them."""
    if not SHARED_ROBOTS.is_dir():
        pytest.skip(f"reference descriptions not found at {SHARED_ROBOTS} (../shared is absent)")
    return SHARED_ROBOTS
