"""Flights in lanes: up to LANES flights of one structure side by side in one generated kernel.

The batch kernel (engine/generate.py, `generate(..., lanes=LANES)`) is the generated step with
every variable one entry per flight, the flight innermost (structure of arrays: row r of `mem`
holds flight l's entry at mem[r LANES + l]), each block of the step a loop over the flights
with no branch in it, and no records: per flight it adds each row into the sums of
metrics.SUMS, from which metrics.metrics_from_sums gives the metrics of sim.finish. A flight
that fails is marked (its failure code and step) and its sums stop there; the others fly on.
A flight's numbers do not depend on the other flights of its block, nor on its lane.

The kernel draws each flight's sensor noise (outliers included) and plant noise and makes
its wind (mean and Dryden turbulence) itself (quadsmc.noise, from the flight's seed) when the
flight was built for it (sim.build's draw_in_kernel: `noise` and `plant_noise` are then each
flight's draw parameters); otherwise they are packed per segment from the flight's arrays,
the same numbers. A seed sweep's block (generate's shared)
holds its one configuration once, not per flight.

What it flies: what the generated tier flies (the components trace; no missing measurement,
no IMU; late ones too, their noise drawn in the kernel), metrics only (a batch that keeps
series flies each flight on its own).
A flight that fails at its first step has no row to take metrics from as sim.finish does (it
takes the half-written first row): `fly_block` returns None for it, to be flown on its own.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadsmc.engine.generate import FAIL_LINALG, draw_parameters, draw_rows, lane_rows
from quadsmc.envelope import FAIL_NONE, failure_message
from quadsmc.metrics import (
    ROW_VALUES,
    SUMS,
    WINDOW_SUMS,
    metrics_from_sums,
    settle_row,
    sums_start,
    window_rows,
)

# flights per block: 4 AVX-512 vectors of float64. 32 flew 1.25-1.35x the vehicle-steps of 64
# and 1.15x those of 16 (benchmarks/lanes.py --lanes, interleaved in one process): a block's
# rows stream through the caches once per step, and 64 flights' did not stay close enough
LANES = 32
# steps flown per call: a block's inputs for them are packed at once (32 flights x 8192 steps
# of 3 wind entries, and where the kernel does not draw them 6 measurements and 12 plant-noise
# entries: 6-44 MB), whatever the flight's length
SEGMENT_STEPS = 8192


def lanes_flown(n: int, lanes: int = LANES) -> int:
    """The lanes a block of n flights flies (the kernel's nl): n rounded up to whole vectors
    of this host (engine/native.py lane_width), at most `lanes`. The lanes past n fly the
    first flight again; those past nl are not flown (a block of 8 costs a quarter of 32's)."""
    from quadsmc.engine.native import lane_width

    w = lane_width()
    return min(lanes, -(-n // w) * w)


def block_key(flight: Any, gen: Any, settle_time: float) -> tuple:
    """What flights of one block must share besides their program: the time base, the inputs'
    shapes and the rows the metrics keep."""
    tm, inp = flight.timing, flight.inputs
    return (gen.digest, tm.n_steps, tm.dt, tm.control_every, tm.delay, inp.sensor_noise.shape,
            inp.wind.shape, inp.plant_noise.shape, settle_time)


def _column(blocks: np.ndarray, values: list[np.ndarray]) -> None:
    """blocks[..., i] = values[i], and the first flight's values in the lanes no flight fills."""
    n = len(values)
    blocks[..., :n] = np.stack(values, axis=-1)  # one transposing copy, not n strided ones
    if n < blocks.shape[-1]:  # unused lanes fly the first flight again
        blocks[..., n:] = blocks[..., :1]


def fly_block(flights: list[Any], programs: list[Any], kernel: Any, settle_time: float
              ) -> list[dict[str, Any] | None]:
    """Fly up to LANES flights of one block key on their batch kernel: each one's metrics as
    sim.finish gives them (failed, failure_reason and failure_time_s included), or None for a
    flight that failed at its first step."""
    gen = programs[0]
    W = gen.lanes
    if not 0 < len(flights) <= W:
        raise ValueError(f"a block holds 1 to {W} flights, got {len(flights)}")
    f0 = flights[0]
    nl = lanes_flown(len(flights), W)
    tm, inp = f0.timing, f0.inputs
    N, dt = tm.n_steps, tm.dt
    rows_at = lane_rows(gen.init.size, gen.binit.size, gen.ring_width)
    if gen.shared:  # one configuration for the block: its values once, not per flight
        if any(p is not gen and (p.digest != gen.digest or not np.array_equal(p.params, gen.params))
               for p in programs):
            raise ValueError("a shared-configuration block's flights must have one configuration")
        params = np.array(gen.params, dtype=float)
    else:
        params = np.empty((gen.params.size, W))
        _column(params, [p.params for p in programs])
    rings = (tm.delay + 1) * gen.ring_width  # a late measurement's (generate.py)
    mem = np.empty((rows_at["pro"] + max(gen.n_pro + rings, 1), W))
    _column(mem[:rows_at["bst"]], [p.init for p in programs])
    _column(mem[rows_at["bst"]:rows_at["rs"]], [p.binit.astype(float) for p in programs])
    rs = mem[rows_at["rs"]:rows_at["fcode"]]
    rs[:] = math.nan
    rs[ROW_VALUES.index("rejected")] = 0.0
    mem[rows_at["fcode"]] = 0.0
    mem[rows_at["fstep"]] = 0.0
    mem[rows_at["stage"]:rows_at["pro"]] = 0.0
    mem[rows_at["pro"] + gen.n_pro:] = 0.0
    n0 = settle_row(N, dt, settle_time)
    wlen = window_rows(dt)
    nwin = max(1, (N - n0) // wlen)
    start = sums_start(nwin)
    mem[rows_at["acc"]:rows_at["stage"]] = start[:len(SUMS), None]
    wacc = np.zeros((nwin * WINDOW_SUMS, W))
    se = tm.sample_every
    m = max(inp.sensor_idx.size, 1)
    seg = max(1, SEGMENT_STEPS // se) * se
    args = (params.reshape(-1), mem.reshape(-1), wacc.reshape(-1))
    drawn = f0.draws is not None  # the kernel draws the sensor and plant noise (noise.py)
    if drawn:
        noise = np.empty((draw_rows(f0.draws)["rows"], W))
        _column(noise, [draw_parameters(f.draws) for f in flights])
        plant_noise = np.zeros((24, W))
        if f0.draws.plant_factors.shape[0]:
            _column(plant_noise, [f.draws.plant_factors.reshape(-1) for f in flights])
    for first in range(0, max(N, 1), seg):
        last = min(first + seg, N)
        k0, k1 = first // se, -(-last // se)
        if not drawn:
            noise = np.zeros((max(k1 - k0, 1), m, W))
            if inp.sensor_noise.size:
                _column(noise, [f.inputs.sensor_noise[k0:k1] for f in flights])
        wind = np.zeros((last - first if inp.wind.shape[0] else 1, 3, W))
        if inp.wind.shape[0]:
            _column(wind, [f.inputs.wind[first:last] for f in flights])
        if not drawn:
            plant_noise = np.zeros((last - first if inp.plant_noise.shape[0] else 1, 12, W))
            if inp.plant_noise.shape[0]:
                _column(plant_noise, [f.inputs.plant_noise[first:last] for f in flights])
        kernel(*args, noise.reshape(-1), wind.reshape(-1), plant_noise.reshape(-1), dt, first, last,
               n0, wlen, nwin, tm.delay, nl)
    acc = np.concatenate([mem[rows_at["acc"]:rows_at["stage"]], wacc])
    fcode, fstep = mem[rows_at["fcode"]], mem[rows_at["fstep"]]
    out: list[dict[str, Any] | None] = []
    control_dt = dt * tm.control_every
    for i, flight in enumerate(flights):
        code = int(fcode[i])
        rows = N if code == FAIL_NONE else int(fstep[i])
        if rows < 1:
            out.append(None)
            continue
        metrics = metrics_from_sums(acc[:, i], rows, N, dt, settle_time, control_dt)
        failure = None
        if code != FAIL_NONE:
            ftm = flight.timing
            reason = ("LinAlgError: Matrix is not positive definite" if code == FAIL_LINALG
                      else failure_message(code, ftm.envelope_tilt, ftm.envelope_error))
            failure = (reason, rows * dt)
        metrics["failed"] = failure is not None
        metrics["failure_reason"] = failure[0] if failure else None
        metrics["failure_time_s"] = failure[1] if failure else None
        out.append(metrics)
    return out
