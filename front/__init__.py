"""molc: a compiler, mutator and interpreter for the actor and game molecules of Fernando &
Vasas, "Design for a Darwinian Brain, Part 2" (2013).

The public API lives in :mod:`molc.api` (the pipeline: load, build, evaluate; and parse, check,
format); the stages live in :mod:`molc.dsl` (language), :mod:`molc.stdlib_atoms` (atom types),
:mod:`molc.interpreter` (working memory, trials, bodies).
"""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("molc")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
