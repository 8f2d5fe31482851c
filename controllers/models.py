"""The model set of a multiple-model controller, as data.

Each model is a hypothesis about the sign of the rotors' effectiveness, written as an input
map ``beta`` (4 x 4): under model i the controller sends ``u_cmd = beta_i (u_eq + u_i + K_l x)``,
so a rotor the model believes inverted gets its whole command (trim included) pre-inverted and
the plant seen by model i's adaptive loop has positive effectiveness again. Section 5 uses the
nominal model (beta_0 = I) and four degraded ones, beta_i = diag(..., -1 at rotor i, ...).
A user adds a model (two rotors inverted, say) by adding a ``ModelHypothesis``; no new code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsim.errors import ConfigError


@dataclass(frozen=True)
class ModelHypothesis:
    """One model of the set: a name and the input map beta (4, 4), invertible."""

    name: str
    beta: np.ndarray

    def __post_init__(self) -> None:
        beta = np.asarray(self.beta, dtype=float)
        if beta.shape != (4, 4) or abs(np.linalg.det(beta)) < 1e-12:
            raise ConfigError(f"model {self.name!r}: beta must be an invertible 4x4 matrix, got shape {beta.shape}")
        object.__setattr__(self, "beta", beta)


def nominal() -> ModelHypothesis:
    return ModelHypothesis("nominal", np.eye(4))


def inverted(*rotors: int) -> ModelHypothesis:
    """Model with the given rotors (numbered 1-4) inverted."""
    signs = np.ones(4)
    for r in rotors:
        if not 1 <= r <= 4:
            raise ConfigError(f"rotor {r} out of range 1-4")
        signs[r - 1] = -1.0
    return ModelHypothesis("rotor " + "+".join(str(r) for r in rotors) + " inverted", np.diag(signs))


def paper_set() -> list[ModelHypothesis]:
    """Section 5's set: index 0 nominal, index i = rotor i inverted (i = 1..4)."""
    return [nominal()] + [inverted(i) for i in range(1, 5)]


def pairs_set() -> list[ModelHypothesis]:
    """The paper's set plus the six two-rotor inversions (11 models), for scaling studies."""
    pairs = [(a, b) for a in range(1, 5) for b in range(a + 1, 5)]
    return paper_set() + [inverted(a, b) for a, b in pairs]


def parse_model_set(text: str) -> list[ModelHypothesis]:
    """A model set from a comma-separated list: ``nominal`` or rotor numbers joined by ``+``.

    ``"nominal,1,2,3,4"`` is Section 5's set; ``"nominal,1,2,3,4,1+2"`` adds rotors 1 and 2
    inverted together. The nominal model must come first (index 0 is what a flight starts on).
    """
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items or items[0] != "nominal":
        raise ConfigError(f"model set {text!r} must start with 'nominal'")
    out = [nominal()]
    for item in items[1:]:
        try:
            rotors = [int(r) for r in item.split("+")]
        except ValueError:
            raise ConfigError(f"model set {text!r}: {item!r} is not rotor numbers joined by '+'") from None
        if len(set(rotors)) != len(rotors):
            raise ConfigError(f"model set {text!r}: {item!r} repeats a rotor")
        out.append(inverted(*rotors))
    names = [h.name for h in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"model set {text!r} lists a model twice")
    return out
