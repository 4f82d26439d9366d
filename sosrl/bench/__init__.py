"""Benchmarks behind ``sosrl bench``: figures are measured here, never asserted in tests."""

from sosrl.bench.envs import ENV_BENCHES, EnvBenchResult, bench_box_pushing

__all__ = ["ENV_BENCHES", "EnvBenchResult", "bench_box_pushing"]
