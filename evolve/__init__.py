"""The Darwinian loop (``molc evolve``): populations of actor and game molecules that co-evolve,
with long-term memory (Fernando & Vasas 2013, "Overall architecture", lines 1-10 of the
pseudo-code). One module per stage:

- ``rules``: F(a, g), actor fitness across games, the game fitness rules;
- ``similarity``: a similarity measure on molecules' syntax trees;
- ``ltm``: the fixation criterion and long-term memory;
- ``assess``: the fitness assessment of a population, as pure units of work on a process pool;
- ``vary``: selection, replication and mutation, bloat control;
- ``store``: the run store (SQLite) and the dumps derived from it;
- ``report``: the per-generation table, plots and lineages of a run;
- ``loop``: one generation after another, resumable.
"""
