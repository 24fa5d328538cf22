"""``hplan data ...``: the learned planner's data (importers of real logs; more to come).

``planning_learning`` (and with it lanelet2 and pyarrow) is imported inside the commands so
``hplan --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

import click

#: Failed episodes named on the console; the report lists them all.
FAILURES_SHOWN = 5


@click.group()
def data() -> None:
    """Driving data for the learned planner: import real logs."""


@data.command("import")
@click.argument("src", type=click.Path(exists=True))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="folder for <domain>/<log id>/ (map.osm, scenario.yaml, log) and import_report.json")
@click.option("--map", "map_ref", default=None,
              help="map of this project's bags that name none (a shipped map name or an .osm file); "
                   "overrides the map a bag names")
def import_command(src: str, out: str, map_ref: str | None) -> None:
    """Import every log under SRC (a log, or a folder searched recursively): ScenarioNet pickles
    (read with a restricted unpickler), AV2 sensor logs, AV2 motion-forecasting scenarios and this
    project's rosbag2 recordings (hplan sim --record, the switch's event bags, hplan data to-bag).
    Unreadable sources are skipped with the file and the reason."""
    from planning_learning.real_import import COVERAGE_TARGET, import_all

    report = import_all(src, out, echo=click.echo, map_ref=map_ref)
    click.echo(f"imported {report['imported']} log(s), skipped {report['skipped']}; "
               f"{len(report['below_coverage_target'])} below {COVERAGE_TARGET:.0%} route coverage; "
               f"report in {out}/import_report.json")


@data.command("expert")
@click.option("--count", required=True, type=click.IntRange(min=1), help="episodes to generate")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="seed of the first episode")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="folder for the episodes' logs")
@click.option("--workers", default=None, type=click.IntRange(min=1), help="processes (default: every core)")
@click.option("--perturb-share", default=0.3, show_default=True, type=click.FloatRange(0.0, 1.0),
              help="share of episodes with one displacement of the ego (recovery data)")
@click.option("--map", "map_refs", multiple=True,
              help="maps to draw from (repeatable): a shipped map name, an .osm file, or a folder searched for "
                   "imported map.osm files (hplan data import output); default: urban and test_track")
@click.option("--expert-config", "expert_config", default=None, type=click.Path(exists=True, dir_okay=False),
              help="the expert's parameter file (default: planning_sim/config/expert.yaml; "
                   "planning_sim/config/expert_v1.yaml is the one the shipped model's data came from)")
def expert(count: int, seed: int, out: str, workers: int | None, perturb_share: float,
           map_refs: tuple[str, ...], expert_config: str | None) -> None:
    """Generate COUNT expert demonstrations in-process (no ROS) on every core and write them as
    logs; prints the throughput and the samples they will give."""
    import os

    from planning_common.params import ParameterError
    from planning_learning.expert_data import generate_episodes
    from planning_learning.generator import SHIPPED, expand_maps

    workers = workers or os.cpu_count() or 1
    try:
        maps = expand_maps(map_refs) if map_refs else SHIPPED
    except ValueError as error:
        raise click.BadParameter(str(error), param_hint="--map") from None
    with click.progressbar(length=count, label=f"expert episodes on {workers} process(es)") as bar:
        try:
            report = generate_episodes(count, seed, out, workers=workers, perturb_share=perturb_share, maps=maps,
                                       expert_config=expert_config, progress=lambda _: bar.update(1))
        except ParameterError as error:
            raise click.BadParameter(str(error), param_hint="--expert-config") from None
    click.echo(f"{report['episodes']} episodes ({len(report['failed'])} failed), {report['simulated_s'] / 3600:.2f} h "
               f"simulated in {report['wall_s']:.0f} s: {report['sim_per_wall']}x real time on {workers} process(es)")
    for failure in report["failed"][:FAILURES_SHOWN]:
        click.echo(f"  failed: seed {failure['seed']}: {failure['error']}")
    if len(report["failed"]) > FAILURES_SHOWN:
        click.echo(f"  ... {len(report['failed']) - FAILURES_SHOWN} more in {Path(out) / 'expert_report.json'}")
    if report["valid_share"] is None:
        raise click.ClickException("no episode was driven: every one failed (reasons above)")
    click.echo(f"expert trajectories valid in {report['valid_share']:.2%} of {report['expert_cycles']} cycles; "
               f"{report['collisions']} collisions, {report['red_light_violations']} red-light violations, "
               f"{report['speeding_s']} s above a limit; about {report['samples_estimate']} samples")


@data.command("build")
@click.option("--from", "roots", required=True, multiple=True, type=click.Path(exists=True),
              help="folders of logs (hplan data import / hplan data expert output); repeatable")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="dataset folder")
@click.option("--stride", default=0.1, show_default=True, type=click.FloatRange(min=0.05), help="s between samples")
@click.option("--pseudo-ego/--no-pseudo-ego", default=False, show_default=True,
              help="every moving vehicle with enough history and future serves as an ego too")
@click.option("--encoder", "encoder_file", default=None, type=click.Path(exists=True, dir_okay=False),
              help="scene-encoder configuration (default: planning_common/config/scene_encoder.yaml)")
def build(roots: tuple[str, ...], out: str, stride: float, pseudo_ego: bool, encoder_file: str | None) -> None:
    """Turn logs into sharded training samples with a filter report and a split manifest (by log)."""
    from planning_common.scene_encoder import load_encoder_params
    from planning_learning.samples import build_dataset

    encoder = load_encoder_params(encoder_file) if encoder_file else None
    index = build_dataset(roots, out, stride=stride, pseudo_ego=pseudo_ego, encoder=encoder, echo=click.echo)
    removed = ", ".join(f"{k} {v}" for k, v in sorted(index["filter"]["removed"].items())) or "none"
    click.echo(f"{index['samples']} samples from {len(index['logs'])} logs in {len(index['shards'])} shard(s), "
               f"{index['samples_per_s']} samples/s; removed: {removed}; splits: "
               + ", ".join(f"{k} {len(v)} logs" for k, v in index["splits"].items()))


@data.command("to-bag")
@click.argument("log", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out", required=True, type=click.Path(), help="bag directory to write")
def to_bag(log: str, out: str) -> None:
    """Write the imported log in folder LOG (from hplan data import) as an environment-model
    rosbag2 bag (/env/*, /clock), to replay a real drive through the stack."""
    from planning_learning.to_bag import write_env_bag

    path = write_env_bag(log, out)
    click.echo(f"wrote {path}")


@click.group()
def bench() -> None:
    """Benchmarks that print their figures."""


@bench.command("scene")
@click.option("--calls", default=2000, show_default=True, type=click.IntRange(min=10), help="encoder calls timed")
def bench_scene_command(calls: int) -> None:
    """Scene-encoding time per call for a dense urban scene, on one thread (p99 target: 5 ms)."""
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from planning_bench.scene import bench_scene

    bench_scene(calls, echo=click.echo)


@bench.command("expert")
@click.option("--scenario", "scenario_name", default="test_track_lap", show_default=True, help="a shipped scenario")
def bench_expert(scenario_name: str) -> None:
    """The expert's time to goal against its frozen v1 (no corner cutting), the fallback's (the same
    in-process loop) and the least time the posted limits and the OCP's bounds allow."""
    from planning_sim.expert import EXPERT_V1_CONFIG, ExpertDriver, drive_episode, load_expert_params, \
        minimum_time_to_goal
    from planning_sim.scenario import load_shipped_scenario
    from planning_sim.world import World
    from safety_fallback_node.core import load_fallback_params

    scenario = load_shipped_scenario(scenario_name)
    minimum = minimum_time_to_goal(World(scenario))
    rows = []
    drivers = (("expert", load_expert_params()), ("expert v1 (no corner cutting)", load_expert_params(EXPERT_V1_CONFIG)),
               ("fallback", load_fallback_params()))
    for name, params in drivers:
        world = World(scenario)
        episode = drive_episode(world, ExpertDriver(world.hdmap, params, world.vehicle))
        m = episode.summary["metrics"]
        rows.append((name, m["time_to_goal"], episode.valid_share, m["collisions"], m["speed_limit_exceedance_time"],
                     m["lane_departure_time"]))
    click.echo(f"{scenario_name}: least time the limits allow {minimum:.1f} s (along the lanes' own lines)")
    for name, time_to_goal, valid, collisions, speeding, off_lane in rows:
        shown = "not reached" if time_to_goal is None else f"{time_to_goal:.1f} s ({time_to_goal / minimum:.3f}x)"
        click.echo(f"  {name:29s} time to goal {shown}, validator {valid:.1%} of cycles, {collisions} collisions, "
                   f"{speeding:.1f} s above a limit, {off_lane:.1f} s off the lanes")


COMMANDS = [data, bench]
