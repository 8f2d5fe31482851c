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


def torque_inverted(rotor: int, mixing: np.ndarray) -> ModelHypothesis:
    """Model with only the reaction torque of ``rotor`` (1-4) reversed (fault ``invert-torque``).

    This is not a per-rotor sign: with ``mixing`` the (4, 4) map from commands to [T, L, M, N]
    (Eq. 6), the faulty vehicle's map is ``mixing'`` = mixing with the yaw entry of the rotor
    negated, and the command map that makes it look nominal again is
    ``beta = mixing'^-1 mixing`` (so ``mixing' beta = mixing``), a full 4 x 4 matrix.
    """
    if not 1 <= rotor <= 4:
        raise ConfigError(f"rotor {rotor} out of range 1-4")
    mixing = np.asarray(mixing, dtype=float)
    flipped = mixing.copy()
    flipped[3, rotor - 1] *= -1.0
    return ModelHypothesis(f"rotor {rotor} torque inverted", np.linalg.solve(flipped, mixing))


def paper_set() -> list[ModelHypothesis]:
    """Section 5's set: index 0 nominal, index i = rotor i inverted (i = 1..4)."""
    return [nominal()] + [inverted(i) for i in range(1, 5)]


def pairs_set() -> list[ModelHypothesis]:
    """The paper's set plus the six two-rotor inversions (11 models), for scaling studies."""
    pairs = [(a, b) for a in range(1, 5) for b in range(a + 1, 5)]
    return paper_set() + [inverted(a, b) for a, b in pairs]


def parse_model_set(text: str, mixing: np.ndarray | None = None) -> list[ModelHypothesis]:
    """A model set from a comma-separated list: ``nominal``, rotor numbers joined by ``+``
    (those rotors inverted), or ``tK`` (only rotor K's reaction torque inverted; needs the
    vehicle's ``mixing`` matrix, see :func:`torque_inverted`).

    ``"nominal,1,2,3,4"`` is Section 5's set; ``"nominal,1,2,3,4,1+2"`` adds rotors 1 and 2
    inverted together; ``"nominal,1,2,3,4,t1,t2,t3,t4"`` adds the torque-only inversions. The
    nominal model must come first (index 0 is what a flight starts on).
    """
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items or items[0] != "nominal":
        raise ConfigError(f"model set {text!r} must start with 'nominal'")
    out = [nominal()]
    for item in items[1:]:
        if item.startswith("t"):
            if not item[1:].isdigit():
                raise ConfigError(f"model set {text!r}: {item!r} is not tK with K a rotor number")
            if mixing is None:
                raise ConfigError(f"model set {text!r}: {item!r} needs the vehicle's mixing matrix")
            out.append(torque_inverted(int(item[1:]), mixing))
            continue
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
