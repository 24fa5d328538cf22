"""The promotion rule of the retraining loop: a candidate replaces the current model only if it is
no worse on any domain.

``judge(current, candidate)`` takes two ``hplan evaluate`` reports of the same samples (same
domains, same sample counts: anything else is refused, since it would compare different things)
and compares the learned planner's metrics per domain. A metric is worse when the candidate's
value exceeds the current one by more than its tolerance (``TOLERANCES``: relative for the
ADEs, absolute for the rates and counts, so that noise on a handful of samples does not decide).
The verdict carries the side-by-side table that says why.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Judged metrics (lower is better) -> (relative, absolute) tolerance.
TOLERANCES = {
    "pos_ade_8s": (0.02, 0.0),
    "vel_ade_8s": (0.02, 0.0),
    "heading_ade_deg_8s": (0.05, 0.0),
    "collision_rate_4s": (0.0, 0.002),
    "collision_rate_8s": (0.0, 0.005),
    "red_light_crossings": (0.0, 0.0),
    "off_corridor_rate": (0.0, 0.01),
}
PLANNER = "planner"


@dataclass(frozen=True)
class Comparison:
    domain: str
    metric: str
    current: float
    candidate: float
    worse: bool


@dataclass(frozen=True)
class Verdict:
    promote: bool
    comparisons: tuple[Comparison, ...]

    @property
    def reasons(self) -> list[str]:
        worse = [c for c in self.comparisons if c.worse]
        if not worse:
            return [f"no worse on any of {len({c.domain for c in self.comparisons})} domains"]
        return [f"{c.domain}: {c.metric} {c.current:.4g} -> {c.candidate:.4g}" for c in worse]

    def table(self) -> str:
        lines = ["| domain | metric | current | candidate | |", "|---|---|---|---|---|"]
        for c in self.comparisons:
            lines.append(f"| {c.domain} | {c.metric} | {c.current:.4g} | {c.candidate:.4g} | "
                         f"{'worse' if c.worse else 'ok'} |")
        verdict = "promoted" if self.promote else "not promoted"
        return "\n".join(lines) + f"\n\nVerdict: {verdict} ({'; '.join(self.reasons)}).\n"


def _worse(metric: str, current: float, candidate: float) -> bool:
    relative, absolute = TOLERANCES[metric]
    return candidate > current * (1.0 + relative) + absolute


def judge(current: dict, candidate: dict) -> Verdict:
    domains, other = current["domains"], candidate["domains"]
    if set(domains) != set(other):
        raise ValueError(f"the reports cover different domains: {sorted(domains)} vs {sorted(other)}")
    comparisons = []
    for domain in sorted(domains):
        if domains[domain]["samples"] != other[domain]["samples"]:
            raise ValueError(f"{domain}: {domains[domain]['samples']} samples vs {other[domain]['samples']}: "
                             "not the same samples")
        if PLANNER not in domains[domain] or PLANNER not in other[domain]:
            raise ValueError(f"{domain}: a report without the planner's metrics")
        for metric in TOLERANCES:
            a, b = float(domains[domain][PLANNER][metric]), float(other[domain][PLANNER][metric])
            comparisons.append(Comparison(domain, metric, a, b, _worse(metric, a, b)))
    return Verdict(not any(c.worse for c in comparisons), tuple(comparisons))


__all__ = ["Comparison", "TOLERANCES", "Verdict", "judge"]
