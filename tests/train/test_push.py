"""Pushing the export with the hub out of reach (offline mode unset, connection refused): one line that says
where the export is and the `hf upload` command that pushes it later; the export is untouched."""

import os
import subprocess
import sys
import textwrap


def test_push_without_network_says_where_the_export_is(tmp_path):
    export = tmp_path / "policy"
    export.mkdir()
    (export / "config.json").write_text('{"type": "cqnas"}')
    script = textwrap.dedent(f"""
        from cqnas_lerobot.train.export import push_policy
        try:
            push_policy("{export}", "user/cqnas-test")
        except Exception as err:
            print(type(err).__name__)
            print(err)
    """)
    env = {k: v for k, v in os.environ.items() if k != "HF_HUB_OFFLINE"}
    env.update(HF_ENDPOINT="http://127.0.0.1:9")  # nothing listens there: the connection is refused
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    lines = done.stdout.splitlines()
    assert lines[0] == "UserError", done.stdout + done.stderr[-2000:]
    assert len(lines) == 2  # one line
    assert f"the export is on disk at {export}" in lines[1]
    assert f"`hf upload user/cqnas-test {export}`" in lines[1] and "huggingface-cli" not in lines[1]
    assert (export / "config.json").read_text() == '{"type": "cqnas"}'
