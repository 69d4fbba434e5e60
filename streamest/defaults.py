"""Defaults that both the CLI's help and the API show, kept where importing them costs nothing."""

DEMO_DIR = "streamest-demo"  # the demo's own folder: its earlier outputs there are replaced
DEMO_HOURS = 6.0  # the demo's pass (the `pass` scenario's 6 h)
