"""Pictures of molecules and runs: ``molc plot`` (a trace over time), ``molc graph`` (a
molecule as a graph) and ``molc video`` (a rendered trial).

Why: the only other way to see what the robot did is to read the JSON trace by hand.

The package, one module per picture (this file only names what the CLI and users import):

* ``trace_plot``: reading a JSON-lines trace, game scores per trial, the plot;
* ``graph``: a built program as a :class:`GraphModel`, its DOT text, rendering to PNG/SVG;
* ``graph_drawing``: the matplotlib drawing of a graph where Graphviz is not installed;
* ``video``: a trial run headless and rendered frame by frame to ``.mp4`` or ``.gif``;
* ``errors``: :class:`PictureError`, what every picture command refuses bad input with.

Matplotlib is used through ``Figure`` and the Agg canvas only (never ``pyplot``), so nothing
here sets a global backend or opens a window; it, PyBullet and imageio are imported only when a
picture is drawn.
"""
from __future__ import annotations

from .errors import PictureError
from .graph import (GraphCluster, GraphModel, GraphNode, dot_quote, graph_dot, graph_model,
                    model_dot, render_dot, render_graph)
from .graph_drawing import graph_figure
from .trace_plot import (DEFAULT_PANELS, GameKey, Trace, TrialSpan, choose_keys, game_keys,
                         plot_trace, read_trace, trial_scores)
from .video import (ArmRenderer, Camera, FrameTap, NaoRenderer, VideoWriter, parse_camera,
                    record_video)

__all__ = [
    "PictureError", "DEFAULT_PANELS", "TrialSpan", "Trace", "GameKey", "read_trace", "game_keys",
    "trial_scores", "choose_keys", "plot_trace", "GraphNode", "GraphCluster", "GraphModel",
    "dot_quote", "graph_model", "graph_dot", "model_dot", "render_dot", "render_graph",
    "graph_figure", "Camera", "parse_camera", "NaoRenderer", "ArmRenderer", "FrameTap",
    "VideoWriter", "record_video",
]
