"""``pytest --cpu-times FILE``: each test's CPU seconds, largest first, with the total.

CPU seconds are those of the pytest process and of the subprocesses it waited for (``resource``'s
``RUSAGE_SELF`` + ``RUSAGE_CHILDREN``); Ray's workers are not its children and are not counted.
Unlike wall time, CPU time holds on a busy 2-core machine, so it says which tests to make cheaper
when the suite nears its 10-minute bound (``make test-times``).
"""
import resource

import pytest

_TIMES = pytest.StashKey[list]()


def pytest_addoption(parser):
    parser.addoption("--cpu-times", metavar="FILE", default=None,
                     help="write each test's CPU seconds (with waited-for subprocesses) to FILE")


def cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not item.config.getoption("--cpu-times"):
        yield
        return
    start = cpu_seconds()
    yield
    item.config.stash.setdefault(_TIMES, []).append((cpu_seconds() - start, item.nodeid))


def pytest_sessionfinish(session):
    path = session.config.getoption("--cpu-times")
    if path:
        rows = sorted(session.config.stash.get(_TIMES, []), reverse=True)
        lines = [f"{sum(t for t, _ in rows):.1f} s of CPU in {len(rows)} tests"] + [f"{t:8.2f}  {n}" for t, n in rows]
        with open(path, "w") as fh:
            fh.write("\n".join(lines) + "\n")
