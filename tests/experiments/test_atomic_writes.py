"""Parallel launches of one experiment (one lane per seed) write its summary.md and results.json at the
same moments: neither may fail, and the file left is one whole write."""

import multiprocessing

import pytest

from experiments.common.files import write_json, write_text


def _write_many(path, tag, n):
    for i in range(n):
        write_text(path, f"{tag} {i}\n" * 100)
        write_json(path.with_suffix(".json"), {"tag": tag, "i": i})


# the children only write files: no lock another thread of the pytest worker holds is taken in them
@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_two_processes_writing_one_file_both_finish_and_leave_a_whole_write(tmp_path):
    path = tmp_path / "summary.md"
    context = multiprocessing.get_context("fork")  # spawn would import the experiments package again (~30 s)
    workers = [context.Process(target=_write_many, args=(path, tag, 100)) for tag in ("a", "b")]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=120)
    assert [w.exitcode for w in workers] == [0, 0]
    lines = set(path.read_text().splitlines())
    assert len(lines) == 1 and lines.pop().split()[0] in ("a", "b")
    assert not list(tmp_path.glob("*.tmp"))
