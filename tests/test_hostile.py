"""The hostile-input corpus (tests/hostile): every reading command on malformed and adversarial
variants of each format, in subprocesses under a memory cap and a timeout.

Default suite: one subprocess per format runs all of that format's cases
in-process (kescl's start-up cost paid once). The slow test gives every case
its own subprocess. Both print the number of cases and runs per format.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hostile import corpus

TESTS = Path(__file__).resolve().parent
MEMORY_GIB = 3            # address-space cap: PoCL and the BLAS threads reserve ~1.5 GiB virtual
PEAK_RSS_LIMIT = 1 << 30  # what "peak memory under 1 GB" measures: resident memory
TIMEOUT_S = 60


def _run_batch(cases, tmp_path, name) -> dict:
    cases_file, results_file = tmp_path / f"{name}.json", tmp_path / f"{name}.out.json"
    cases_file.write_text(json.dumps([c.to_json() for c in cases]))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    budget = TIMEOUT_S * sum(len(c.commands) for c in cases) + 60
    subprocess.run([sys.executable, "-m", "hostile.runner", str(cases_file), str(results_file),
                    "--memory-gib", str(MEMORY_GIB), "--timeout", str(TIMEOUT_S)],
                   env=env, check=True, timeout=budget)
    return json.loads(results_file.read_text())


def _report(fmt, cases, rows, peak):
    bad = [r for r in rows if not r["ok"]]
    print(f"\n{fmt}: {len(cases)} cases ({sum(c.valid for c in cases)} valid controls), {len(rows)} runs, "
          f"{len(bad)} problems, peak RSS {peak / 2**20:.0f} MiB")
    for r in bad[:20]:
        print(f"  {r['case']} | {r['command']} | {r['problem']} | {r.get('message', '')[:160]}")
    return bad


CORPUS = corpus()


@pytest.mark.parametrize("fmt", sorted(CORPUS))
def test_every_reading_command_fails_cleanly_on_the_corpus(fmt, tmp_path):
    cases = [c for c in CORPUS[fmt] if not c.slow]
    result = _run_batch(cases, tmp_path, "batch")
    bad = _report(fmt, cases, result["rows"], result["peak_rss_bytes"])
    assert not bad, f"{len(bad)} of {len(result['rows'])} runs misbehaved"
    assert len(result["rows"]) == sum(len(c.commands) for c in cases)
    assert result["peak_rss_bytes"] < PEAK_RSS_LIMIT


@pytest.mark.slow
@pytest.mark.parametrize("fmt", sorted(CORPUS))
def test_full_corpus_one_subprocess_per_case(fmt, tmp_path):
    rows, peak = [], 0
    for k, case in enumerate(CORPUS[fmt]):
        result = _run_batch([case], tmp_path, f"case{k}")
        rows += result["rows"]
        peak = max(peak, result["peak_rss_bytes"])
    bad = _report(fmt, CORPUS[fmt], rows, peak)
    assert not bad and peak < PEAK_RSS_LIMIT


# How README.md's reliability paragraph names each format's count.
README_NAMES = {"model JSON": "model files", "capture files": "captures", "journals (--resume)": "journals",
                "CSV (import, eval)": "CSVs", "plans": "plans", "MERL .binary": "MERL `.binary`",
                "anisotropic .bsdf": "anisotropic `.bsdf`", "EXR tables, env maps": "EXR tables and environment maps",
                "RGL tensor .bsdf": "RGL tensor files", "USD scenes (bake)": "USD scenes"}


def test_readme_states_the_corpus_counts():
    import re

    text = " ".join((TESTS.parent / "README.md").read_text().split())
    assert sorted(README_NAMES) == sorted(CORPUS)
    for fmt, words in README_NAMES.items():
        m = re.search(rf"(\d[\d,]*) {re.escape(words)}(?!\w)", text)
        assert m, f"README.md does not give the number of {words}"
        assert int(m.group(1).replace(",", "")) == sum(not c.slow for c in CORPUS[fmt]), fmt
