"""Shared test setup.

- The pure cores import from src/ (no install needed for them).
- DDS is isolated per test session: its own ROS_DOMAIN_ID and localhost-only discovery over UDP
  (support.LOCALHOST_DDS: no shared memory, as the nodes run on the rig), set
  before anything imports rclpy, and inherited by every node a test starts.
- Tests that start nodes need the built workspace (`make test` builds it first) and fail,
  not skip, when it is missing.
- Under pytest-xdist (`make test` runs two workers) every test that starts a graph (it asks for
  ``ros_workspace``, ``domain`` or ``ros``: marked ``graph``) or judges the wall clock (a module's
  ``wallclock`` mark) runs in one xdist group, so they still run one at a time, as their timing
  checks were measured; the pure tests run beside them on the other worker at a lower CPU
  priority, so they take only what a graph leaves. So do the tests marked ``untimed``: they need
  the install (``ros_workspace``) but start no graph. A lockstep graph is not one of them: its results
  do not depend on speed, but its launcher's stop timeouts do (measured: starved at nice 10, nodes
  missed the 5 s SIGINT stop).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from support import LOCALHOST_DDS, PACKAGES, PYTHON_PACKAGES, pick_domain

ROOT = Path(__file__).resolve().parents[1]
for pkg in PYTHON_PACKAGES:
    path = str(ROOT / "src" / pkg)
    if path not in sys.path:
        sys.path.insert(0, path)

# Domain IDs 0..101 and 215..232 are the safe range for Fast DDS's port mapping; the session's own
# is held host-wide as a test's is (support.pick_domain), so parallel runs and xdist workers on one
# machine never see each other.
os.environ.pop("ROS_DOMAIN_ID", None)
os.environ["ROS_DOMAIN_ID"] = str(pick_domain())
os.environ.update(LOCALHOST_DDS)  # one host, off the network, no shared memory
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ["UWARM_ROOT"] = str(ROOT)


GRAPH_FIXTURES = frozenset({"ros_workspace", "domain", "ros"})
PURE_NICE = 10  # the pure tests' CPU niceness beside a graph (a graph's nodes keep 0)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "graph: starts ROS nodes (a DDS graph); one at a time under xdist")
    config.addinivalue_line("markers", "wallclock: judges timing on the wall clock (heartbeats, wire times); "
                            "runs with the graphs, one at a time")
    config.addinivalue_line("markers", "untimed: needs the built workspace but starts no graph (imports, CDR): runs "
                            "beside the timed graphs, at the pure tests' niceness")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if GRAPH_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.graph)
        if _timed(item):
            item.add_marker(pytest.mark.xdist_group("graph"))


def _timed(item: pytest.Item) -> bool:
    """A test whose checks depend on the CPU it gets: a graph on the wall clock, or a wall-clock judgement."""
    return bool(item.get_closest_marker("graph") or item.get_closest_marker("wallclock")) and \
        item.get_closest_marker("untimed") is None


def pytest_runtest_setup(item: pytest.Item) -> None:
    """Beside a graph on the other worker, a pure test yields the CPU to it (only under xdist; a
    worker that may not raise its priority back keeps the one it has)."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        return
    want = 0 if _timed(item) else PURE_NICE
    with contextlib.suppress(PermissionError):
        os.setpriority(os.PRIO_PROCESS, 0, want)


@pytest.fixture(scope="session")
def ros_workspace() -> Path:
    """The colcon install/ with every uwarm package; fails loudly if `make setup` was not run."""
    install = ROOT / "install"
    missing = [p for p in PACKAGES if not (install / p).is_dir()]
    if missing or "install/uwarm_msgs" not in os.environ.get("AMENT_PREFIX_PATH", ""):
        pytest.fail(f"workspace not built/sourced (missing {missing}); run tests via `make test`")
    return install


@pytest.fixture()
def src_msg_prefix(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An ament prefix whose share/uwarm_msgs is the source tree, plus the wheels' share/.

    For tests of .msg handling that must not depend on a colcon build."""
    prefix = tmp_path_factory.mktemp("prefix")
    (prefix / "share").mkdir()
    (prefix / "share" / "uwarm_msgs").symlink_to(ROOT / "src" / "uwarm_msgs")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([str(prefix), str(ROOT / ".venv")]))
    return prefix


@pytest.fixture
def domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS_DOMAIN_ID of the test's own (support.pick_domain), set for the nodes it starts."""
    from support import pick_domain, release_domain

    domain_id = pick_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    for key, value in LOCALHOST_DDS.items():
        monkeypatch.setenv(key, value)
    yield domain_id
    release_domain(domain_id)


@pytest.fixture
def ros(domain: int, request: pytest.FixtureRequest):
    """(node, executor) on the test's own domain, in a context of its own; torn down after."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from uwarm_ros.rosutil import init_rclpy

    ctx = Context()
    init_rclpy(context=ctx, domain_id=domain)
    node = Node(f"test_peer_{request.node.name.split('[')[0][-40:]}", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.fixture()
def rclpy_context():
    """An initialized rclpy for the test process, shut down afterwards."""
    import rclpy
    from uwarm_ros.rosutil import init_rclpy

    init_rclpy()
    yield rclpy
    rclpy.shutdown()


@pytest.fixture(scope="session")
def dask_client():
    """A dask Client on a LocalCluster of 2 worker processes (1 thread each), as the sweeps' default
    backend builds it; one per test session (starting one costs seconds)."""
    from distributed import Client, LocalCluster
    from uwarm_lab.distributed import LOCAL_CLUSTER_OPTIONS

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, **LOCAL_CLUSTER_OPTIONS) as cluster, \
            Client(cluster) as client:
        yield client


@pytest.fixture(scope="session", autouse=True)
def _no_real_live_token(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """No test reads or makes this user's live operator token (~/.config/uwarm/live_token): the
    session's nodes find theirs in a temporary directory (uwarm_tools.live_token.ENV_FILE)."""
    from uwarm_tools.live_token import ENV_FILE

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(ENV_FILE, str(tmp_path_factory.mktemp("live-token") / "live_token"))
        yield


@pytest.fixture
def live_token_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The test's own live token file (not made yet), for the live_node it starts."""
    from uwarm_tools.live_token import ENV_FILE

    path = tmp_path / "uwarm-config" / "live_token"
    monkeypatch.setenv(ENV_FILE, str(path))
    return path
