"""Batches on a real dask.distributed LocalCluster (two worker processes) against one machine."""

from __future__ import annotations

import pytest

pytest.importorskip("dask.distributed")

from quadsmc.engine import flight_seeds, simulate_batch  # noqa: E402
from quadsmc.engine.distributed import close_client, connect, simulate_distributed  # noqa: E402
from quadsmc.scenario import load_scenario  # noqa: E402


@pytest.mark.slow
def test_a_cluster_gives_bitwise_the_rows_of_one_machine(tmp_path, monkeypatch) -> None:
    import json
    import os

    base = load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0.1"])
    overrides = [[f"simulation.seed={s}", f"vehicle.m={0.5 + 0.01 * i}"]
                 for i, s in enumerate(flight_seeds(7, 12))]
    overrides.append(["simulation.seed=3", "sensors.faults.dropout_fraction=0.3"])  # generic
    log = tmp_path / "compiles.jsonl"
    monkeypatch.setenv("QUADSMC_COMPILE_LOG", str(log))  # the workers inherit it
    client = connect(workers=2)
    try:
        assert len(client.scheduler_info()["workers"]) == 2
        far = simulate_distributed(base, overrides, client, chunk=3, tier="prefer")
        # resumed: the flights already flown are taken as they are, the others journaled
        landed: list[int] = []
        done = {i: (far.rows[i], far.seconds[i], far.engines[i]) for i in (0, 1, 2, 7)}
        again = simulate_distributed(base, overrides, client, chunk=3, tier="prefer", done=done,
                                     on_row=lambda i, row, sec, eng: landed.append(i))
    finally:
        close_client(client)
    assert sorted(landed) == [i for i in range(13) if i not in done]
    assert again.rows == far.rows
    near = simulate_batch(base, overrides, workers=2, tier="prefer")
    assert far.rows == near.rows  # bitwise: the same floats, the same order
    tiers = [e.split(" ")[0] for e in far.engines]  # the reasons may be worded differently
    assert tiers == [e.split(" ")[0] for e in near.engines]
    assert tiers == ["lanes"] * 12 + ["generic"]
    # a local cluster's batch kernel is compiled by the client, not by each worker at once (a
    # flight that falls back to the generic loop, the dropout one, compiles where it flies);
    # this bites when the kernel is not cached yet, as on CI's empty cache, where before the
    # change both workers logged its compile
    compiles = [json.loads(x) for x in log.read_text().splitlines()] if log.exists() else []
    assert all(c["pid"] == os.getpid() for c in compiles if c["kind"] == "lanes"), compiles


def test_the_cli_refuses_a_scheduler_and_a_local_cluster_at_once(tmp_path) -> None:
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "quadsmc", "montecarlo", "paper", "--runs", "2",
                          "--workers", "2", "--scheduler", "tcp://127.0.0.1:1",
                          "--out", str(tmp_path / "mc")], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "error: --scheduler, --workers: give one (a running scheduler, or a local cluster of N workers)"]
    assert not (tmp_path / "mc").exists()
