"""Batches past one machine: `simulate_batch`'s flights in chunks on a dask.distributed cluster.

    pip install 'quadsmc[dask]'
    dask scheduler                      # on one machine: prints its address, tcp://HOST:8786
    dask worker tcp://HOST:8786         # on each machine that flies (quadsmc installed there)
    quadsmc montecarlo paper --runs 100000 --scheduler tcp://HOST:8786

or `--workers N` for a LocalCluster of N worker processes on this machine. The client decides
once, for each set of components, which engine tier flies it ("prefer" the generated kernel
where the flights trace, or "generic"), so every worker makes the same choice whatever its
cache holds; each chunk is a `simulate_batch` of consecutive flights in one worker process
(one thread), and the rows come back in the order of the overrides. A flight's numbers depend
only on its scenario and that tier, so the result is bitwise the one `simulate_batch` gives on
one machine with the same tiers (tests/test_distributed.py, with a real LocalCluster).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from quadsmc.engine.batch import BatchResult, choose_tiers, simulate_batch
from quadsmc.scenario import Scenario, apply_overrides, validate_scenario


class ClusterError(Exception):
    """The cluster could not be reached or started (the message says which and why)."""


def connect(scheduler: str | None = None, workers: int | None = None) -> Any:
    """A dask.distributed Client: to a running scheduler at ADDRESS, or to a LocalCluster of
    `workers` processes (one thread each) started here and closed with the client."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise ClusterError("--scheduler / --workers need dask: pip install 'quadsmc[dask]'") from exc
    try:
        if scheduler:
            return Client(scheduler, timeout=10)
        cluster = LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
        client._quadsmc_cluster = cluster  # closed with it (close_client)
        return client
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"--scheduler {scheduler}: cannot connect ({exc})" if scheduler
                           else f"--workers {workers}: cannot start a local cluster ({exc})") from exc


def close_client(client: Any) -> None:
    cluster = getattr(client, "_quadsmc_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def _chunk(base: dict, overrides: list[list[str]], tier: str, record_every: int,
           series_keys: Sequence[str] | None) -> BatchResult:
    return simulate_batch(validate_scenario(base), overrides, record_every, workers=1,
                          series_keys=series_keys, tier=tier)


def simulate_distributed(base: Scenario, overrides: Sequence[Sequence[str]], client: Any,
                         record_every: int = 0, series_keys: Sequence[str] | None = None,
                         tier: str = "auto", chunk: int | None = None,
                         progress: Callable[[int, int], None] | None = None) -> BatchResult:
    """`simulate_batch` on a cluster (see the module docstring). chunk: flights per task
    (default: about four tasks per worker, at most 200 flights each)."""
    data = base.to_dict()
    scenarios = [validate_scenario(apply_overrides(data, list(ov))) for ov in overrides]
    tiers = ["prefer" if t != "generic" else t for t in choose_tiers(scenarios, tier)]
    n = len(scenarios)
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    size = chunk or max(1, min(200, -(-n // (4 * n_workers))))
    tasks = []  # (first index, count, future); a chunk holds flights of one tier
    i = 0
    while i < n:
        j = i + 1
        while j < n and j - i < size and tiers[j] == tiers[i]:
            j += 1
        fut = client.submit(_chunk, data, [list(o) for o in overrides[i:j]], tiers[i], record_every,
                            series_keys, pure=False)
        tasks.append((i, j - i, fut))
        i = j
    from dask.distributed import as_completed

    by_future = {fut: (start, count) for start, count, fut in tasks}
    rows: list[Any] = [None] * n
    series: list[Any] = [None] * n
    seconds = [0.0] * n
    engines = [""] * n
    done = 0
    for fut in as_completed(list(by_future)):
        start, count = by_future[fut]
        part: BatchResult = fut.result()
        rows[start:start + count] = part.rows
        if part.series is not None:
            series[start:start + count] = part.series
        seconds[start:start + count] = part.seconds
        engines[start:start + count] = part.engines
        done += count
        if progress is not None:
            progress(done, n)
    return BatchResult(rows=rows, series=series if record_every > 0 else None,
                       overrides=[list(o) for o in overrides], seconds=seconds, engines=engines)
