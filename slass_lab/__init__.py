"""The SLASS lab: the ``slass`` command (:mod:`.cli`), the seeded experiments and studies
(:mod:`.experiments`) and the speed benchmarks (:mod:`.benchmarks`). The simulator, filter and
envs are :mod:`slass_env`; the controllers :mod:`policies`; training :mod:`train`."""
