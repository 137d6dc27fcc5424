"""The settings of Successor Options on a finite env (the random walk and its SR), apart from
``warp_sro.tabular.finite`` so that a config names them without importing gymnasium."""

from __future__ import annotations

import dataclasses
import typing

from warp_sro.base.config import check_choice, check_int

SR_SOURCES = ("exact", "td")
SRSource = typing.Literal["exact", "td"]  # SR_SOURCES as a type: the command line lists them


@dataclasses.dataclass
class FiniteConfig:
    """The random walk and the SR of a finite environment.

    transitions: random-walk transitions collected (over all copies of the env); envs: copies of the
    env stepped together (a gymnasium sync vector env); sr_source: the SR the sub-goals come from,
    "exact" ((I - gamma P)^-1 of the empirical model, the certainty-equivalent answer) or "td"
    (TD(0) on the same transitions, the paper's; both are computed and their difference reported);
    td_epochs: TD passes over the transitions (alpha from sr.alpha to sr.alpha_final over them)."""

    transitions: int = 200_000  # random-walk transitions collected, over all copies of the env
    envs: int = 8  # copies of the env stepped together (a gymnasium sync vector env)
    sr_source: SRSource = "exact"  # the SR of the sub-goals: exact ((I - gamma P)^-1 of the walk's model) or td
    td_epochs: int = 4  # TD(0) passes over the transitions (alpha from --sr.alpha to --sr.alpha-final)

    def validate(self, where: str = "finite"):
        """Raise ConfigError naming the first setting out of range (``where`` prefixes its name)."""
        check_int(f"{where}.transitions", self.transitions, 1, 2**31 - 1)
        check_int(f"{where}.envs", self.envs, 1, 4096)
        check_choice(f"{where}.sr_source", self.sr_source, SR_SOURCES)
        check_int(f"{where}.td_epochs", self.td_epochs, 1, 10_000)
