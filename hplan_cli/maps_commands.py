"""``hplan maps``: regenerate and inspect the Lanelet2 maps."""

from __future__ import annotations

from pathlib import Path

import click


@click.group()
def maps() -> None:
    """The Lanelet2 maps the project ships (test_track, urban) and any other .osm map."""


@maps.command("build")
@click.option("--output", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="folder to write into (default: the package's shipped-maps folder)")
def maps_build(output: Path | None) -> None:
    """Regenerate the shipped maps and their id table (maps.yaml), deterministically."""
    from planning_common.maps import HDMap, shipped_maps_dir
    from planning_common.maps.builder import build_all

    for path in build_all(output or shipped_maps_dir()):
        if path.suffix == ".osm":
            hdmap = HDMap.load(path)
            click.echo(f"{path}: {len(hdmap.lanelet_ids())} lanelets, {len(hdmap.regulatory_elements())} "
                       f"regulatory elements, {len(hdmap.routing_errors())} routing-graph errors")
        else:
            click.echo(str(path))


@maps.command("info")
@click.argument("map_name")
@click.option("--origin", nargs=2, type=float, default=None, metavar="LAT LON",
              help="projection origin for a .osm path (default: the project's 49.0 8.4)")
def maps_info(map_name: str, origin: tuple[float, float] | None) -> None:
    """Summarise MAP_NAME: a shipped map's name or a path to a .osm file."""
    from planning_common.maps import DEFAULT_ORIGIN, SHIPPED_MAPS, HDMap, MapLoadError

    try:
        if map_name in SHIPPED_MAPS:
            hdmap = HDMap.load_shipped(map_name)
        elif Path(map_name).suffix == ".osm":
            hdmap = HDMap.load(map_name, origin or DEFAULT_ORIGIN)
        else:
            raise click.BadParameter(f"{map_name!r} is neither a shipped map ({', '.join(SHIPPED_MAPS)}) nor a .osm path")
    except (FileNotFoundError, MapLoadError) as error:
        raise click.ClickException(str(error)) from None
    rules: dict[str, int] = {}
    for rule in hdmap.regulatory_elements():
        rules[type(rule).__name__] = rules.get(type(rule).__name__, 0) + 1
    limits = sorted({round(hdmap.speed_limit(i) * 3.6) for i in hdmap.lanelet_ids()})
    click.echo(f"map {hdmap.map_id}: {len(hdmap.lanelet_ids())} lanelets; regulatory elements "
               f"{', '.join(f'{k} {v}' for k, v in sorted(rules.items())) or 'none'}; speed limits {limits} km/h; "
               f"{len(hdmap.routing_errors())} routing-graph errors")


COMMANDS = [maps]
