"""The paper's settings per grid (Section 4; ../shared/reference/successor-options.md)."""

import dataclasses


@dataclasses.dataclass(frozen=True)
class GridProtocol:
    k: int  # number of options
    e: float  # NU/AE ratio: options : actions = 1 : e
    steps: int  # SMDP training steps per (start, goal) pair
    option_steps: int  # transitions per option in the authors' code


PAPER = {
    "grid-1": GridProtocol(k=4, e=15, steps=50_000, option_steps=1_000_000),
    "grid-2": GridProtocol(k=5, e=15, steps=50_000, option_steps=2_000_000),
    "grid-3": GridProtocol(k=10, e=50, steps=500_000, option_steps=50_000_000),
    "grid-4": GridProtocol(k=10, e=50, steps=500_000, option_steps=50_000_000),
}

# Maps that are not the paper's: 4 options, e = 15, 50,000 steps unless told otherwise.
DEFAULT = GridProtocol(k=4, e=15, steps=50_000, option_steps=1_000_000)


def protocol(env: str) -> GridProtocol:
    return PAPER.get(str(env), DEFAULT)
