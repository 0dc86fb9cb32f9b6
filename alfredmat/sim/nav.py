"""The expert's navigation modes (sim/expert.py implements them): a choice of the evaluation's settings, in a
module of its own so that the settings (and the command line) name it without loading the world."""

from __future__ import annotations

from typing import Literal, get_args

ExpertNav = Literal["expert", "computed", "replay"]
EXPERT_NAV: tuple[str, ...] = get_args(ExpertNav)
