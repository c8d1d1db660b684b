"""A test policy for the ray backend's failure handling (imported by the Ray workers, see test_ray.py).

``fail-on-seed`` plays ``greedy-value`` and, at every episode's reset, appends its process id to
``flag_dir/attempts_<seed>.txt``; where ``flag_dir/fail_<seed>`` exists it then raises (file content
``raise``) or kills its own process (``kill``).
"""

import os
from pathlib import Path

from marl_restore.policies.heuristics import GreedyValuePolicy
from marl_restore.policies.protocol import register


@register("fail-on-seed")
class FailOnSeedPolicy(GreedyValuePolicy):
    def __init__(self, flag_dir: str, **kw):
        super().__init__(**kw)
        self.flag_dir = Path(flag_dir)

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        with open(self.flag_dir / f"attempts_{seed}.txt", "a") as fh:
            fh.write(f"{os.getpid()}\n")
        flag = self.flag_dir / f"fail_{seed}"
        if flag.is_file():
            if flag.read_text().strip() == "kill":
                os._exit(3)
            raise RuntimeError(f"planted failure on seed {seed}")
        super().reset(env_info, seed)
