"""Light programs at fleet scale: the cost of turning a formation's program into every drone's
colour at every sample (`showc.show.lights`), beside the trajectory it colours.

    .venv/bin/python bench/lights.py                       # 1,000 and 10,000 drones
    .venv/bin/python bench/lights.py --drones 5000 --samples 1200

Per fleet size: a grid formation with a gradient, a slot part that strobes and a fade during
the hold; a random assignment of drones to slots (the last 1 % parked); then the per-drone
settings (`slot_indices`, `drone_looks`) and the colours of a transition and hold of
`--samples` samples (`evaluate`). Prints process CPU time and wall time of each stage, and
CPU time per drone-sample. Nothing here is asserted on.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from showc.show import lights
from showc.show.formations import grid_slots
from showc.show.schema import Fade, GridShape, Strobe


def _timed(fn, *args):  # type: ignore[no-untyped-def]
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.process_time() - cpu, time.perf_counter() - wall


def run(n: int, samples: int) -> None:
    side = int(np.ceil(np.sqrt(n)))
    slots = grid_slots(GridShape(rows=side, columns=side, spacing_m=3.0))[: int(n * 0.99)]
    m = len(slots)
    along = (slots[:, 0] - slots[:, 0].min()) / np.ptp(slots[:, 0])
    rgb = (1 - along)[:, None] * np.array([1.0, 0.0, 0.0]) + along[:, None] * np.array([0, 0, 1.0])
    base = lights.look(rgb, Fade(during="hold", start_s=0.5, duration_s=2.0), None)
    strobing = lights.look(
        rgb, base_fade := Fade(during="hold", duration_s=2.0), Strobe(period_s=0.4)
    )
    chosen = np.zeros(m, dtype=bool)
    chosen[: m // 10] = True
    program = lights.LightProgram(
        base.where(chosen, strobing), (), lights.look(np.zeros((1, 3)), base_fade, None)
    )
    rng = np.random.default_rng(1)
    order = rng.permutation(n)
    goals = np.vstack([slots, np.full((n - m, 3), 1e3) + np.arange(n - m)[:, None]])[order]
    in_slot = order < m
    slot_of, cpu_a, wall_a = _timed(lights.slot_indices, goals, in_slot, slots)
    looks, cpu_b, wall_b = _timed(lights.drone_looks, program, slot_of)
    times = 0.1 * np.arange(samples)
    colours, cpu_c, wall_c = _timed(
        lights.evaluate, looks, np.zeros((n, 3)), 0.1 * samples / 2, times
    )
    per = cpu_c / (n * samples) * 1e9
    print(
        f"{n:>7,} drones x {samples:,} samples: slot_indices {cpu_a:.3f} s cpu ({wall_a:.3f} wall), "
        f"drone_looks {cpu_b:.3f} s ({wall_b:.3f}), evaluate {cpu_c:.3f} s ({wall_c:.3f}), "
        f"{per:.1f} ns cpu per drone-sample, colours {colours.nbytes / 1e6:,.0f} MB"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, nargs="*", default=[1_000, 10_000])
    parser.add_argument("--samples", type=int, default=600)
    args = parser.parse_args()
    for n in args.drones:
        run(n, args.samples)


if __name__ == "__main__":
    main()
