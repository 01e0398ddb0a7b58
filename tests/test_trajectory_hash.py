"""The default model's trajectories, pinned bit for bit: a restructuring or an interface change
(infos, kwargs, autoreset) must leave every seeded episode of every route untouched.

The env routes are pinned exactly (the env, the filters and the learned agents give the same
bits under a generic numba build). MI's route is pinned too, but its compiled objective lets the
compiler fuse and reorder (``fastmath``), so on another CPU model its bits may differ by ~1e-13 m:
that route is compared only on the CPU model the pin was recorded on.
"""

from __future__ import annotations

import platform

import pytest

from slass_lab.experiments import trajectory_hash as th

PINNED = {
    "gym": "244a5b92a4a2cf473afff93673a02a4078869cdbce413a7f4b459192d77becd8",
    "vector": "289cead3506b9df90394f92579189f5cdf6b869bf8d60f569234242ccafd4a97",
    "pettingzoo": "454d5ea738bcf6c7eacf919058d59cedee7af9cd5c972573c3b866c74f6f7c68",
}
PINNED_MI = "0ad8f26a721a62789e0e52609a091c976e693dcdae0df7d9be11682845bf540d"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


@pytest.mark.parametrize("route", sorted(PINNED))
def test_env_routes_are_pinned(route):
    fn = {"gym": th.gym_route, "vector": th.vector_route, "pettingzoo": th.pettingzoo_route}[route]
    assert fn({}) == PINNED[route]


def test_mi_route_is_pinned_on_the_recording_cpu():
    got = th.mi_route({})
    if "EPYC" not in _cpu_model() and got != PINNED_MI:
        pytest.skip(f"MI's fastmath kernel is CPU-model dependent; recorded on an AMD EPYC, this is {_cpu_model()!r}")
    assert got == PINNED_MI
