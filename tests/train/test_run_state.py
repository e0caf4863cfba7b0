"""RunState round-trips through JSON in place: whatever holds it, or its Generator (the Collector's warm-up
draws, the replay's batches), sees the restored run and draws what the saved run would have drawn next."""

import json

from cqnas_lerobot.train.run_state import RunState


def test_state_dict_round_trips_through_json_in_place():
    saved = RunState.start(seed=3)
    saved.update, saved.env_step, saved.online_episodes, saved.online_successes, saved.updates_due = (
        7,
        40,
        3,
        1,
        8,
    )
    saved.evals.append({"phase": "offline", "update": 5, "env_step": 0, "success_rate": 0.5, "final": True})
    saved.rng.random(11)
    on_disk = json.loads(json.dumps(saved.state_dict()))

    restored = RunState.start(seed=99)
    generator = restored.rng
    restored.load_state_dict(on_disk)
    assert restored == saved  # counters and evaluations
    assert restored.rng is generator  # the same object: a Collector built before the restore draws from it
    assert restored.rng.random() == saved.rng.random()
    assert restored.final_eval("offline")["update"] == 5 and restored.phase_done("offline")
    assert not restored.phase_done("online")


def test_a_checkpoint_of_the_offline_phase_owes_no_update():
    """Checkpoints written before updates_due was a counter hold it only once the online phase began."""
    state_dict = RunState.start(seed=0).state_dict()
    del state_dict["state"]["updates_due"]
    state = RunState()
    state.load_state_dict(state_dict)
    assert state.updates_due == 0 and state.update == 0
