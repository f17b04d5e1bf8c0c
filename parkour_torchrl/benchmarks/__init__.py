"""Throughput mains, one per part that is timed, each run as ``python -m parkour_torchrl.benchmarks.<name>``.

================  ==============================================================
module            what it times
================  ==============================================================
:mod:`.envs`      ``ParkourEnv`` steps/s against the bare physics of the same model
:mod:`.terrain`   what the terrain costs a simulation: box pool, grid, height fields
:mod:`.sensors`   depth images/s of the ``DepthCamera`` against the bare ray cast
================  ==============================================================

They sit above every layer they time (the env, the terrain, the sensors) and nothing
in the package imports them.
"""
