"""Where a cqnas-train run is: its counters, its evaluation history, the updates its env steps owe, and the
numpy Generator that draws its batches and warm-up actions. A checkpoint holds `state_dict()`; a resume loads
it back in place, so whatever holds the RunState (or its Generator) sees the restored run."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

COUNTERS = ("update", "env_step", "online_episodes", "online_successes", "updates_due")


@dataclass
class RunState:
    update: int = 0  # gradient updates made (both phases)
    env_step: int = 0  # online env steps taken (all envs together)
    online_episodes: int = 0  # finished online episodes stored in the replay
    online_successes: int = 0  # of which successful (relabelled as demos)
    updates_due: int = 0  # the updates the env steps taken owe (utd_ratio); a save mid-step may be behind it
    evals: list[dict] = field(default_factory=list)  # every evaluation's row, in order
    rng: np.random.Generator = field(default_factory=np.random.default_rng, compare=False, repr=False)

    @classmethod
    def start(cls, seed: int) -> RunState:
        return cls(rng=np.random.default_rng(seed))

    def state_dict(self) -> dict:
        """Plain JSON values: {"state": counters and evaluations, "np_rng": the Generator's state}."""
        counters = {name: getattr(self, name) for name in COUNTERS}
        return {"state": {**counters, "evals": self.evals}, "np_rng": self.rng.bit_generator.state}

    def load_state_dict(self, state_dict: dict) -> None:
        """In place: the same RunState and Generator objects, now at the checkpoint's point."""
        state = state_dict["state"]
        for name in COUNTERS:
            setattr(
                self, name, int(state.get(name, 0))
            )  # updates_due: absent in a checkpoint of the offline phase
        self.evals = list(state["evals"])
        self.rng.bit_generator.state = state_dict["np_rng"]

    def final_eval(self, phase: str) -> dict | None:
        """The phase's final evaluation row (None while the phase has not ended)."""
        return next((e for e in self.evals if e["phase"] == phase and e.get("final")), None)

    def phase_done(self, phase: str) -> bool:
        return self.final_eval(phase) is not None
