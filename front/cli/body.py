"""``molc body``: a body's sensor and motor keys, or the NAO's URDF."""
from __future__ import annotations

import click

from molc.cli.common import _body_spec, _shape
from molc.jsonout import dumps


@click.command()
@click.argument("name", default="nao")
@click.option("--urdf", is_flag=True, help="Print the generated URDF of the body (NAO only).")
@click.option("--mode", type=click.Choice(["fixed", "free"]), default="free", show_default=True,
              help="With --urdf: fixed torso or free-standing model.")
@click.option("--json", "as_json", is_flag=True, help="The key namespace as JSON.")
def body(name: str, urdf: bool, mode: str, as_json: bool) -> None:
    """A body's sensor and motor keys; with --urdf, the project's NAO model for other tools."""
    spec = _body_spec(name, None)
    if urdf:
        if name != "nao":
            raise click.UsageError("--urdf exists for the nao only")
        from molc.interpreter.bodies import export_urdf
        click.echo(export_urdf(mode), nl=False)
        return
    keys = [("sensor", k) for k in spec.sensors.values()] + [("motor", k) for k in spec.motors.values()]
    if as_json:
        click.echo(dumps({"name": spec.name, "doc": spec.doc, "tick_seconds": spec.tick_seconds,
                               "joints": list(spec.joints), "aliases": dict(spec.aliases),
                               "keys": [{"role": r, "key": k.key, "shape": list(k.shape),
                                         "low": k.low, "high": k.high, "unit": k.unit,
                                         "doc": k.doc} for r, k in keys]}, indent=2))
        return
    click.echo(f"{spec.name}: {spec.doc} (tick {spec.tick_seconds * 1000:g} ms)")
    for role, k in keys:
        rng = f" [{k.low:g}, {k.high:g}]" if k.low is not None and k.high is not None else ""
        click.echo(f"  {role:6} {k.key:34} {_shape(k.shape):10} {k.unit}{rng}  {k.doc}")
    if spec.aliases:
        click.echo(f"  ({len(spec.aliases)} ALMemory aliases, e.g. {next(iter(spec.aliases))})")
