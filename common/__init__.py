"""Neutral helpers shared by every layer (the lowest layer: imports nothing of the
project). `cli`: one-line argparse errors and numeric argument types; `payload`: strict
decoding of JSON request payloads; `queries`: JSON replies to Zenoh queries."""
