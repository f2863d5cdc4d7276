"""``bt-companion replay LOG [--tree T]``: run an episode again from its decision log; same decisions?

The log's header names the scenario, seed, tree, perception, rate, faults and run config. The
episode is run again with every non-geometric reasoner profile (a VLM) replaced by its
recorded answers, each released after the delay it took in the recorded run, so the re-run
needs no model, no network and no key. The geometric reasoner, perception and control are run
for real. The new decisions are compared with the recorded ones line by line, and the first
divergence is printed (exit 1), or ``identical`` (exit 0).

Compared: each line's time, kind and content (members, cells, reasons, sources, membership
changes, gate rules and commands, stop reasons). Not compared: who produced an answer and its
measured latency (a replayed answer says ``replay`` and its latency is the recorded delay) and
the model's reasoning text, which the replay copies. ``--tree`` runs another tree on the same
episode: where it first decides differently is the point of the comparison.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

IGNORED = ("backend", "latency_s", "reasoning", "profile")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("replay", help="run an episode again from its decisions.jsonl and compare")
    parser.add_argument("log", metavar="LOG", help="a decisions.jsonl written by sim --record or --decisions")
    parser.add_argument("--tree", help="run this tree instead of the recorded one")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--recorded", metavar="PROFILE", action="append", default=[],
                        help="feed this profile's recorded answers even if it is geometric (repeatable)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bt_companion.errors import UserError

    log_path = Path(args.log)
    if not log_path.is_file():
        raise UserError(f"{log_path}: no such decision log")
    try:
        result = replay(log_path, tree=args.tree, recorded_profiles=tuple(args.recorded))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps(result))
    elif result["identical"]:
        print(f"identical ({result['decisions']} decisions)")
    else:
        d = result["divergence"]
        print(f"diverged at decision {d['index']} (log line {d['index'] + 2}):")
        print(f"  recorded: {json.dumps(d['recorded'])}")
        print(f"  replayed: {json.dumps(d['replayed'])}")
    return 0 if result["identical"] else 1


def replay(log_path: Path, tree: str | None = None, recorded_profiles: tuple[str, ...] = ()) -> dict[str, Any]:
    """Re-run the logged episode; the first divergence of the decisions, or identical.

    ``recorded_profiles``: profiles whose recorded answers are fed even though they are geometric
    (every non-geometric profile's are).
    """
    from bt_companion.decisions import DecisionLog, read_decisions
    from bt_companion.errors import UserError
    from bt_companion.reasoning.replay import ReplayFilter, outcomes_from_log
    from bt_companion.sim.runner import run_episode
    from bt_companion.sim.scenario import load_scenario

    entries = read_decisions(log_path)
    if not entries or entries[0]["kind"] != "episode":
        raise UserError(f"{log_path}:1: not an episode's decision log (its first line must be kind 'episode')")
    header, recorded = entries[0], entries[1:]
    config = dict(header.get("config") or {})
    profiles = dict(config.get("reasoners") or {})
    replayed = {name: p for name, p in profiles.items()
                if isinstance(p, dict) and (p.get("backend") != "geometric" or name in recorded_profiles)}
    # a replayed profile runs as the geometric backend with its worker settings, its answers replaced
    config["reasoners"] = {**profiles, **{name: _as_replayed(config, name) for name in replayed}}
    if not profiles:
        config.pop("reasoners", None)
    flt = ReplayFilter({name: outcomes_from_log(recorded, name) for name in replayed})
    scenario_file = header.get("scenario_file") or ""
    scenario = load_scenario(scenario_file if scenario_file and Path(scenario_file).is_file()
                             else str(header["scenario"]))
    result = run_episode(
        scenario, tree or str(header["tree"]), int(header["seed"]), str(header.get("perception", "oracle")),
        rate_hz=float(header.get("rate_hz", 10.0)), config=config, duration_s=header.get("duration_s"),
        faults=header.get("faults_file"), gate=bool(header.get("gate", True)),
        decisions=(log := DecisionLog(None)), reasoner_filter=flt,
    )
    labels = {f"{name}:geometric": f"{name}:{p.get('backend')}" for name, p in replayed.items()}
    del result
    new = [_comparable(e, labels) for e in log.entries[1:]]
    old = [_comparable(e, {}) for e in recorded]
    for i, (a, b) in enumerate(zip(old, new, strict=False)):
        if a != b:
            return {"identical": False, "decisions": len(old), "divergence": {"index": i, "recorded": a, "replayed": b}}
    if len(old) != len(new):
        i = min(len(old), len(new))
        return {"identical": False, "decisions": len(old),
                "divergence": {"index": i, "recorded": old[i] if i < len(old) else None,
                               "replayed": new[i] if i < len(new) else None}}
    return {"identical": True, "decisions": len(old)}


def _as_replayed(config: dict[str, Any], name: str) -> dict[str, Any]:
    """The profile as the replay runs it: the geometric backend with the run's worker settings.

    The settings are the *resolved* ones (a backend's own default deadline and period, the
    deadline a latency model widened), not only those the profile wrote: a replay with the
    geometric backend's defaults would abandon answers the run waited for.
    """
    from bt_companion.reasoning.profiles import resolve_profile

    resolved = resolve_profile(config, name)
    keep: dict[str, Any] = {"deadline_s": resolved.deadline_s, "period_s": resolved.period_s, "seed": resolved.seed}
    if resolved.max_age_s is not None:
        keep["max_age_s"] = resolved.max_age_s
    return {"backend": "geometric", **keep}


def _comparable(entry: dict[str, Any], labels: dict[str, str]) -> dict[str, Any]:
    out = {k: v for k, v in entry.items() if k not in IGNORED}
    source = out.get("source")
    if isinstance(source, str):
        out["source"] = labels.get(source, source)
    return out
