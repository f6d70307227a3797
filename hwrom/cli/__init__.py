"""The `hwrom` command line and the orchestration of local runs."""
