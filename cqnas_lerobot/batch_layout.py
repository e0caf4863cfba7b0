"""The one batch layout that the critic trains on, whoever builds it.

`lerobot-train` builds it with LeRobotDataset + delta_timestamps; `cqnas-train` builds the very same
layout from its in-memory samplers (demo cache, online replay). So `CQNASPolicy.forward` has one input
format, and the numbers are the same under both trainers.

For frame stack S, action sequence length K and bootstrap horizon H (H = n for an n-step backup, H = K
for the chunked backup), an item for time t holds (T = S + H observation slots):

    observation.state               float32 [T, D_s]        frames t-S+1 .. t+H (raw, un-normalised)
    observation.images.<cam>        uint8 or float [T, 3, h, w]   same frames (uint8 0..255 or float 0..1)
    observation.state_is_pad        bool [T]                True where the frame lies outside the episode
    observation.images.<cam>_is_pad bool [T]
    action                          float32 [K, D_a]        a_t .. a_{t+K-1} (raw; past the end: edge-padded)
    action_is_pad                   bool [K]
    next.reward                     float32 [H]             r_t .. r_{t+H-1}
    next.reward_is_pad              bool [H]
    demo                            bool []                 optional: sample is from a successful (demo) episode
    terminal                        bool []                 optional: its episode ended by termination (not
                                                            a time limit); absent: demo episodes terminated
    episode_index                   int64 []
    mc_return                       float32 []              optional (calql_weight > 0): the discounted return
                                                            from t to its episode's end, sum_i gamma^i r_{t+i}
    bc_proposal                     float32 [M, K, D_a]     optional (a BC prior): M chunks of the BC policy's first
                                                            K actions at o_{t+H} (raw; cqnas-train's replay caches
                                                            them per frame as a side column)

Slots 0..S-1 are the stacked observation at t; slots H..H+S-1 are the stacked observation at t+H.
Frames before the episode start repeat the first frame (LeRobot's padding), frames past the end repeat the
last available observation. When the frame t+H lies past the end (observation.state_is_pad[S-1+H]): a
terminated episode gets no bootstrap (discount 0); a truncated one bootstraps from its last available
observation o_{t+m} (m = the unpadded slots after t, at most H) with gamma^m and the first m rewards, as the
authors bootstrap through time limits. A LeRobot dataset stores no observation after the last action, so
there the last frame of a truncated episode has no target (m = 0); online episodes store their final
observation (cqnas_lerobot.data.sampler).
"""

OBS_STATE = "observation.state"
OBS_IMAGE = "observation.image"
OBS_IMAGES_PREFIX = "observation.images."
ACTION = "action"
REWARD = "next.reward"
DONE = "next.done"
SUCCESS = "next.success"
DEMO = "demo"
TERMINAL = "terminal"
PAD_SUFFIX = "_is_pad"
BC_PROPOSAL = "bc_proposal"
MC_RETURN = "mc_return"
# Layout keys that LeRobot's batch converter drops (it keeps observation.*, action, next.reward / done, *_is_pad
# and the dataset's index keys): processor_cqnas.layout_batch_to_transition carries them through.
CARRIED_KEYS = (DEMO, TERMINAL, BC_PROPOSAL, MC_RETURN)


def observation_delta_indices(frame_stack: int, horizon: int) -> list[int]:
    """Frame offsets of the observation window: t-S+1 .. t+H (one window covers both stacks)."""
    return list(range(-(frame_stack - 1), horizon + 1))


def action_delta_indices(action_sequence: int) -> list[int]:
    return list(range(action_sequence))


def reward_delta_indices(horizon: int) -> list[int]:
    return list(range(horizon))


def is_image_key(key: str) -> bool:
    return key == OBS_IMAGE or key.startswith(OBS_IMAGES_PREFIX)
