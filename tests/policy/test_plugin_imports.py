"""What LeRobot pays when it discovers the plugin: `import lerobot_policy_cqnas` registers the policy and loads
the policy code, not the dataset loader, sampler or video decoding (those are cqnas-train's)."""

import subprocess
import sys

TRAINING_SIDE = ["cqnas_lerobot.data.loader", "cqnas_lerobot.data.sampler", "cqnas_lerobot.data.video_frames"]


def test_importing_the_plugin_loads_the_policy_but_not_the_data_loading_side():
    code = (
        "import sys, lerobot_policy_cqnas\n"
        "from lerobot.policies.factory import get_policy_class\n"
        "assert get_policy_class('cqnas').__name__ == 'CQNASPolicy'\n"
        f"print([m for m in {TRAINING_SIDE!r} if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[]"
