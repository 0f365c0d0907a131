"""The optional C tick engine (interpreter/_engine.c); everything else is in pyproject.toml.
Without a C compiler the build goes on and the interpreter runs its generated Python code."""
from setuptools import Extension, setup

setup(ext_modules=[Extension("molc.interpreter._engine", ["interpreter/_engine.c"],
                             optional=True)])
