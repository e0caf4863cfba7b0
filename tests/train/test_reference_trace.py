"""train/ and the BC prior's plumbing reproduce the committed fixed-seed trace (reference_trace.py): every logged
metric every 10 updates within float tolerance, every evaluation's per-episode outcomes exactly."""

import json
import math

import pytest
from reference_trace import TRACE_FILE, pinned_trace


def assert_same(got, want, where: str) -> None:
    if isinstance(want, dict):
        assert set(got) == set(want), f"{where}: keys {sorted(set(got) ^ set(want))} differ"
        for k in want:
            assert_same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert len(got) == len(want), f"{where}: {len(got)} entries, the trace has {len(want)}"
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_same(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(got, bool):
        assert math.isclose(got, want, rel_tol=1e-4, abs_tol=1e-6), f"{where}: {got} != {want}"
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


@pytest.mark.timeout(1500)
def test_train_reproduces_the_reference_trace(tmp_path):
    want = json.loads(TRACE_FILE.read_text())
    got = pinned_trace(tmp_path)
    for kind in want:  # plain, bc_prior
        assert_same(got[kind], want[kind], kind)
