"""Benchmarks: `archimede bench NAME` (kinematics, sim, latency, page), each prints one JSON line;
`archimede bench all --json docs/bench.json` runs them all into that file with the machine and a
calibration (bench/machine.py), and `python -m bench.readme` writes the README's tables from it.
`make bench` does both. Never timed tests."""
