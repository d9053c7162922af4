import concurrent.futures
import multiprocessing
import multiprocessing.context

import pytest
import torch

# One thread: these networks are tiny, so more threads only add overhead, and a seed's run is then
# the same bit for bit alone or in a lockstep batch (what the reproducibility tests check).
torch.set_num_threads(1)

POOLS = {  # where a test process could start one: the executor, any context's Pool
    (concurrent.futures, "ProcessPoolExecutor"): concurrent.futures.ProcessPoolExecutor,
    (multiprocessing.context.BaseContext, "Pool"): multiprocessing.context.BaseContext.Pool,
    (multiprocessing, "Pool"): multiprocessing.Pool,
}


def refuse_pool(*args, **kwargs):
    pytest.fail(
        "this test starts a process pool inside a pytest worker (make test runs two workers, one "
        "per core): train in one process (run_protocol's jobs=1, ge-eval --jobs 1, several seeds "
        "in lockstep), or mark the test `pool` if the pool is what it tests"
    )


@pytest.fixture(autouse=True, scope="session")
def no_process_pools():
    """A process pool started in a test process, module fixtures included, fails the test..."""
    patch = pytest.MonkeyPatch()
    for (module, name), _ in POOLS.items():
        patch.setattr(module, name, refuse_pool)
    yield
    patch.undo()


@pytest.fixture(autouse=True)
def process_pools_in_tests_marked_pool(request, monkeypatch):
    """...unless the test is marked ``pool``: make test runs those apart, in one pytest process."""
    if request.node.get_closest_marker("pool") is not None:
        for (module, name), pool in POOLS.items():
            monkeypatch.setattr(module, name, pool)


LONGEST_FILES = (  # seconds per file under make test on a quiet 2-core machine, longest first
    "tests/eval_protocols/test_demo.py",  # 130
    "tests/ge_agents/test_reproducibility.py",  # 88
    "tests/ge_agents/test_sparse_acrobot.py",  # 80
    "tests/ge_agents/test_actor_critic_learning.py",  # 77
    "tests/ge_agents/test_sparse_mountaincar.py",  # 48
    "tests/ge_agents/test_learning.py",  # 23
    "tests/ge_agents/test_bandit_posterior.py",  # 20
    "tests/ge_agents/test_widths.py",  # 20
)


def pytest_collection_modifyitems(config, items):
    """The longest files first, so both of make test's workers start on one and neither is
    left finishing a long file alone at the end (make test asks xdist to hand out files in
    collection order: ``--no-loadscope-reorder``).
    """
    rank = {path: i for i, path in enumerate(LONGEST_FILES)}
    root = config.rootpath
    items.sort(key=lambda item: rank.get(item.path.relative_to(root).as_posix(), len(rank)))
