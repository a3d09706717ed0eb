"""Deprecated location of the command-line helpers: they live in `common.cli` now (a
neutral module, so that perception and sim_stubs need not import grasp). This re-export
stays until every user imports `common.cli`."""

from common.cli import OneLineParser, fail, finite_float, float_list

__all__ = ["OneLineParser", "fail", "finite_float", "float_list"]
