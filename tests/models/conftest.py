import pytest

from ._render import gl_unavailable_reason


@pytest.fixture(scope="session")
def gl():
    """Skip a rendering test only when no OpenGL backend is installed; any other rendering error fails it."""
    reason = gl_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
