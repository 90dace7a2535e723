"""Benchmark scene generation, validation and pictures; prints figures, asserts nothing.

Run: ``/work/venv/bin/python bench/bench_scene.py [--scenes 100]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def _ms(values: list[float]) -> str:
    return f"median {1e3 * statistics.median(values):7.2f} ms, max {1e3 * max(values):7.2f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=100, help="scenes per kind")
    args = parser.parse_args()

    import celltool_plugins.scenario_palletization as pal

    from celltool.render import render_scene
    from celltool.scene import Scene

    scenario = pal.PalletizationScenario()
    layouts = [0]
    original = pal._layout

    def counted(*a, **k):  # count layout draws
        layouts[0] += 1
        return original(*a, **k)

    pal._layout = counted
    for kind in ("simple", "complex"):
        for boxes in (None, 4):
            times, draws = [], []
            for seed in range(args.scenes):
                layouts[0] = 0
                t = time.perf_counter()
                scenario.generate(pal.PalletizationOptions(kind=kind, boxes=boxes), seed)
                times.append(time.perf_counter() - t)
                draws.append(layouts[0])
            print(
                f"generate {kind:<7} boxes={str(boxes):<4}: {_ms(times)}; layouts drawn: "
                f"mean {statistics.mean(draws):5.1f}, max {max(draws)}"
            )
    pal._layout = original

    scene = scenario.generate(pal.PalletizationOptions(kind="complex", boxes=4), 3)
    text = scene.to_json()
    data = json.loads(text)
    for name, fn in (
        ("to_json", scene.to_json),
        ("from_dict (validate)", lambda: Scene.from_dict(data)),
        ("check", scene.check),
        ("segment_obstacles x7", lambda: [scene.segment_obstacles(k) for k in range(scene.n_segments)]),
    ):
        times = []
        for _ in range(50):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        print(f"{name:<22}: {_ms(times)} (4 boxes, complex, {len(text)} bytes)")

    render_scene(scene, width=160, height=120)  # first call opens the EGL context
    for w, h in ((160, 120), (640, 480)):
        times = []
        for _ in range(5):
            t = time.perf_counter()
            render_scene(scene, width=w, height=h)
            times.append(time.perf_counter() - t)
        print(f"render_scene {w}x{h}: {_ms(times)} (model build, renderer, one frame)")


if __name__ == "__main__":
    main()
