"""Import name that LeRobot's plugin discovery uses (it imports the distribution name `lerobot_policy_cqnas`).

Importing it registers everything cqnas_lerobot registers: the `cqnas` policy config and the
`cqnas_metaworld` and `cqnas_aloha` env configs.
"""

from cqnas_lerobot import *  # noqa: F401,F403
from cqnas_lerobot import __all__  # noqa: F401
