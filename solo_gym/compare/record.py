"""Record chosen cases of a comparison for Rerun, every row of a case side by side.

After the campaign, :func:`record_cases` re-runs the episodes of each chosen case and seed in
this process (episodes are deterministic) into one ``.rrd`` per case and seed,
``DIR/recordings/<scenario>/<case>_seed<k>.rrd``: every row (variant, tuned row, policy row)
under an entity root of its own on one timeline from t = 0, with a 3D view per row and shared
plots of vx and base height against the reference (:func:`solo_gym.recorder.paired_blueprint`),
so the moment one row falls and another recovers is seen at once. ``results.jsonl`` is only
read: each recorded row's metrics are checked against the stored ones.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from solo_gym.campaign.plan import PlannedEpisode
from solo_gym.campaign.store import load_records

logger = logging.getLogger(__name__)

RECORDINGS_DIR = "recordings"


@dataclass
class RecordOutcome:
    """What :func:`record_cases` wrote and what it found."""

    recordings: list[Path] = field(default_factory=list)
    mismatched: list[str] = field(default_factory=list)  # "<scenario>/<case> seed k <row>": metrics differ
    unchecked: list[str] = field(default_factory=list)  # rows without a stored result (their episode failed)


def parse_record_cases(text: str | Sequence[str], planned: Sequence[PlannedEpisode]) -> list[tuple[str, str]]:
    """Return the (scenario, case) pairs named in ``text`` ("push/30N-phase3,straight"), checked against the plan.

    A case is ``SCENARIO/CASE``; a scenario of one case may be named alone. Raises ValueError
    naming the cases that the comparison does not run, with valid ones.
    """
    names = [t.strip() for t in text.split(",")] if isinstance(text, str) else [str(t).strip() for t in text]
    names = [n for n in names if n]
    cases: dict[str, list[str]] = {}
    for item in planned:
        cases.setdefault(item.scenario, [])
        if item.case not in cases[item.scenario]:
            cases[item.scenario].append(item.case)
    valid = [f"{s}/{c}" for s, cs in cases.items() for c in cs]
    if not names:
        raise ValueError(f"--record: no case given; expected SCENARIO/CASE[,...], e.g. {valid[0]}")
    chosen: list[tuple[str, str]] = []
    for name in names:
        scenario, _, case = name.partition("/")
        if not case and len(cases.get(scenario, ())) == 1:
            case = cases[scenario][0]
        if case not in cases.get(scenario, ()):
            shown = ", ".join(valid[:12]) + (f", ... ({len(valid)} in all)" if len(valid) > 12 else "")
            raise ValueError(f"--record: the comparison runs no case {name!r}; valid: {shown}")
        if (scenario, case) not in chosen:
            chosen.append((scenario, case))
    return chosen


def _as_stored(metrics: dict) -> str:
    """Return metrics as results.jsonl writes them (NaN compares equal to NaN there)."""
    return json.dumps(json.loads(json.dumps(metrics)), sort_keys=True)


def recording_file(out: Path, scenario: str, case: str, seed: int) -> Path:
    """Return the recording of a case and seed: ``out/recordings/<scenario>/<case>_seed<k>.rrd``."""
    return Path(out) / RECORDINGS_DIR / scenario / f"{case}_seed{seed}.rrd"


def record_cases(
    out: str | Path, planned: Sequence[PlannedEpisode], cases: Sequence[tuple[str, str]], progress: bool = True
) -> RecordOutcome:
    """Re-run the planned episodes of ``cases`` (every row, every seed) into paired recordings under ``out``.

    Each row's metrics are compared with its record in ``out/results.jsonl`` (left unchanged);
    differences are logged as errors and listed in the outcome.
    """
    from tqdm import tqdm

    from solo_gym import recorder
    from solo_gym.rollout import run_episode

    out = Path(out)
    stored = load_records(out)
    groups: dict[tuple[str, str, int], list[PlannedEpisode]] = {}
    for item in planned:
        if (item.scenario, item.case) in cases:
            groups.setdefault((item.scenario, item.case, item.seed), []).append(item)
    outcome = RecordOutcome()
    bar = tqdm(total=sum(map(len, groups.values())), desc="recording", unit="ep", disable=not progress)
    try:
        for (scenario, case, seed), items in groups.items():
            roots: list[str] = []
            for item in items:
                roots.append(recorder.row_root(item.variant, roots))
            path = recording_file(out, scenario, case, seed)
            stream = recorder.paired_recording(path, list(zip(roots, (i.variant for i in items), strict=True)))
            try:
                for k, (item, root) in enumerate(zip(items, roots, strict=True)):
                    color = recorder.ROW_COLORS[k % len(recorder.ROW_COLORS)]

                    def wrap(env, stream=stream, root=root, label=item.variant, color=color):
                        return recorder.RerunRecorder(env, recording=stream, root=root, label=label, color=color)

                    result = run_episode(
                        item.spec,
                        item.base_variant or item.variant,
                        keep_series=False,
                        wrap=wrap,
                        visual_meshes=True,
                        policy=None if item.policy is None else item.policy.path,
                    )
                    name = f"{scenario}/{case} seed {seed} {item.variant}"
                    record = stored.get(item.key)
                    if record is None:
                        logger.warning("%s: no stored result to check the recording against", name)
                        outcome.unchecked.append(name)
                    elif _as_stored(result.metrics) != _as_stored(record["metrics"]):
                        logger.error("%s: the recorded episode's metrics differ from results.jsonl", name)
                        outcome.mismatched.append(name)
                    bar.update()
            finally:
                recorder.finish_recording(stream)
            outcome.recordings.append(path)
    finally:
        bar.close()
    return outcome
