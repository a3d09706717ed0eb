"""Neutral helpers shared by every layer (the lowest layer: imports nothing of the
project). `cli`: one-line argparse errors and numeric argument types."""
