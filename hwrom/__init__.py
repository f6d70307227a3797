"""HWROM: a runtime for self-organising robot societies on Zenoh.

This is the package a user imports. Under it: ``hwrom.cli`` (the ``hwrom`` command),
``hwrom.harness`` (faults, nemeses, the checker) and ``hwrom.bench`` (the benchmarks).
"""
