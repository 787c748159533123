"""A few dozen fuzzed command lines: exit 0 or a one-line exit 2, nothing left, nothing changed.

The cases and the contract are those of ``tests/fuzz_cli.py``; the long run
by hand is ``python tests/fuzz_cli.py --n 2000``.
"""

from __future__ import annotations

import sys

import pytest

import fuzz_cli

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="forks a child per case")

BAD = ("traceback", "noisy", "hang", "leftover", "input-changed", "corrupt")


def test_fuzzed_command_lines_meet_the_bad_input_contract():
    outcomes = fuzz_cli.campaign_in_fresh_process(48, seed=1)
    kinds = {o["kind"] for o in outcomes}
    assert "clean" in kinds, "the fuzz made no bad input at all"
    bad = [o for o in outcomes if o["kind"] in BAD]
    report = "\n".join(
        f"[{o['kind']}] {o['name']}: exit {o['code']} {o['detail']} | "
        + (o["stderr"].strip().splitlines() or [""])[-1][:200]
        for o in bad
    )
    assert not bad, f"{len(bad)} of {len(outcomes)} cases broke the contract:\n{report}"
