import pytest


def pytest_addoption(parser):
    parser.addoption("--update", action="store_true",
                     help="rewrite checked-in generated files (docs/derivation.md) instead of diffing")


@pytest.fixture(scope="session")
def update(request):
    return request.config.getoption("--update")


@pytest.fixture(scope="session")
def progress_labels():
    """What the verification announced to its progress callback, in order."""
    return []


@pytest.fixture(scope="session")
def result(ctx, progress_labels):
    """The whole verification, run once per session."""
    from sloshgen.derivation import verify

    return verify.run(ctx=ctx, progress=progress_labels.append)


@pytest.fixture(scope="session")
def ctx():
    from sloshgen.derivation import verify

    return verify.Context(2)


@pytest.fixture(scope="session", autouse=True)
def kernel_cache(tmp_path_factory):
    """Compiled kernels go to a per-session cache unless SLOSHGEN_CACHE points elsewhere."""
    import os

    if not os.environ.get("SLOSHGEN_CACHE"):
        os.environ["SLOSHGEN_CACHE"] = str(tmp_path_factory.mktemp("kernel-cache"))
    return os.environ["SLOSHGEN_CACHE"]
