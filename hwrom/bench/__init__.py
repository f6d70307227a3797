"""Benchmark drivers behind ``hwrom bench ...``: each measures the product beside a floor of the same run.

``floor`` is the raw Zenoh floor (one publish to N processes that decode and reply);
``auction``, ``formation``, ``quality`` and ``startup`` drive the product; the
command line in ``hwrom.cli/cmd_bench.py`` only parses options and prints.
"""
