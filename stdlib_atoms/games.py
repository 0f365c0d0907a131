"""Game atoms."""
from __future__ import annotations

from .contract import AtomType, ParamKind, ParamSpec, PortSpec

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM
GAME = frozenset({"game"})


class PredictionError(AtomType):
    """Prediction error."""

    name = "prediction_error"
    inputs = (PortSpec("actual", None), PortSpec("predicted", None))
    outputs = (PortSpec("value", ()),)
    roles = GAME
    summary = "squared prediction error (accumulable)"


class LearningProgress(AtomType):
    """Learning progress."""

    name = "learning_progress"
    params = (ParamSpec("window", I, 50, 2, 10000),)
    inputs = (PortSpec("error", ()),)
    outputs = (PortSpec("value", ()),)
    roles = GAME
    summary = "decrease of mean prediction error between successive windows (Oudeyer et al. 2007)"


class CompressionProgress(AtomType):
    """Compression progress."""

    name = "compression_progress"
    params = (ParamSpec("window", I, 100, 2, 100000), ParamSpec("bins", I, 16, 2, 256),
              ParamSpec("compressor", E, "zlib", choices=("zlib", "bz2", "lzma")))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", ()),)
    roles = GAME
    summary = "improvement in compressed size of the recorded series (Schmidhuber 2006)"


GAME_TYPES = (PredictionError, LearningProgress, CompressionProgress)
