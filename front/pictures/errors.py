"""The one error of every picture command.

Why a module of its own: a trace plot, a graph and a video each refuse bad input with it, and
the CLI turns it into one line and exit 2 without knowing which of them raised it.
"""
from __future__ import annotations


class PictureError(Exception):
    """A problem with the user's input (a trace that is no trace, an unknown key, no ``dot``):
    one line for the CLI, exit 2."""
