"""Evaluation harness: task suites, warm-vs-cold solve benchmarks, speed measurements, plots."""
