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

from quadsmc.engine.batch import (
    BatchInterrupted,
    BatchResult,
    batch_scenarios,
    choose_tiers,
    simulate_batch,
)
from quadsmc.scenario import Scenario, validate_scenario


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
           series_keys: Sequence[str] | None, keep: frozenset[str] = frozenset()) -> BatchResult:
    return simulate_batch(validate_scenario(base), overrides, record_every, workers=1,
                          series_keys=series_keys, tier=tier, keep=keep)


def simulate_distributed(base: Scenario, overrides: Sequence[Sequence[str]], client: Any,
                         record_every: int = 0, series_keys: Sequence[str] | None = None,
                         tier: str = "auto", chunk: int | None = None,
                         progress: Callable[[int, int], None] | None = None,
                         notice: Callable[[str], None] | None = None,
                         done: dict[int, tuple[dict[str, Any], float, str]] | None = None,
                         on_row: Callable[[int, dict[str, Any], float, str], None] | None = None,
                         keep: frozenset[str] = frozenset()) -> BatchResult:
    """`simulate_batch` on a cluster (see the module docstring). chunk: flights per task
    (default: about four tasks per worker, at most 200 flights each). `done` and `on_row` as in
    simulate_batch: the flights already flown are taken as they are, and each landed chunk's
    flights are given to `on_row` (to journal them) as the chunk lands; `keep` as in
    simulate_batch. Ctrl-C cancels the chunks not landed and raises BatchInterrupted. On a
    LocalCluster the kernels are compiled here first (`notice` is told), so that its workers
    load them from the cache."""
    done = done or {}
    data = base.to_dict()
    scenarios, like_base = batch_scenarios(base, overrides)
    # a local cluster's workers share this machine's kernel cache: what they fly is compiled
    # here, once, instead of in every worker at the same time (a remote worker compiles its own)
    local = getattr(client, "_quadsmc_cluster", None) is not None
    tiers = ["prefer" if t != "generic" else t for t in
             choose_tiers(scenarios, tier, lanes=record_every == 0, like_base=like_base,
                          compile_now=local and len(done) < len(scenarios), notice=notice,
                          keep=keep)]
    n = len(scenarios)
    rows: list[Any] = [None] * n
    series: list[Any] = [None] * n
    seconds = [0.0] * n
    engines = [""] * n
    for i, (row, sec, eng) in done.items():
        if 0 <= i < n:
            rows[i], seconds[i], engines[i] = row, sec, eng
    todo = [i for i in range(n) if rows[i] is None]
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    size = chunk or max(1, min(200, -(-len(todo) // (4 * n_workers))))
    tasks = []  # (the flights' indices, future); a chunk holds consecutive flights of one tier
    k = 0
    while k < len(todo):
        m = k + 1
        while m < len(todo) and m - k < size and tiers[todo[m]] == tiers[todo[k]] \
                and todo[m] == todo[m - 1] + 1:
            m += 1
        idx = todo[k:m]
        fut = client.submit(_chunk, data, [list(overrides[i]) for i in idx], tiers[idx[0]],
                            record_every, series_keys, keep, pure=False)
        tasks.append((idx, fut))
        k = m
    from dask.distributed import as_completed

    by_future = dict((fut, idx) for idx, fut in tasks)
    count = n - len(todo)
    try:
        for fut in as_completed(list(by_future)):
            idx = by_future[fut]
            part: BatchResult = fut.result()
            for j, i in enumerate(idx):
                rows[i], seconds[i], engines[i] = part.rows[j], part.seconds[j], part.engines[j]
                if part.series is not None:
                    series[i] = part.series[j]
                if on_row is not None:
                    on_row(i, rows[i], seconds[i], engines[i])
            count += len(idx)
            if progress is not None:
                progress(count, n)
    except KeyboardInterrupt:
        for fut in by_future:
            fut.cancel()
        raise BatchInterrupted(count, n) from None
    return BatchResult(rows=rows, series=series if record_every > 0 else None,
                       overrides=[list(o) for o in overrides], seconds=seconds, engines=engines)
