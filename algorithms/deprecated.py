"""``dqn``'s hyperparameters that became algorithms of their own in 0.1.0, accepted with a warning until 0.3.0.

Before, ``{"dqn": {"value_mixing": "vdn"}}`` and ``{"dqn": {"recurrent_size": 64}}`` switched on value
decomposition and memory inside ``dqn``; they are the variants ``dqn_vdn``, ``dqn_qmix`` and ``dqn_recurrent`` now
(``dqn_mixing.py``, ``dqn_recurrent.py``). ``DQN(scenario, hyperparameters, seed)`` given those keys still builds
the variant they meant, with a ``DeprecationWarning`` saying what to write instead. This file goes in 0.3.0.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from typing import Any

MOVED = ("value_mixing", "mixing_embed_dim", "recurrent_size", "sequence_length")
"""``dqn``'s hyperparameters that switched on what are variants of their own now."""
MOVED_WARNING = (
    "dqn: {given} deprecated since 0.1.0 and will be removed in 0.3.0: value mixing and memory are algorithms of "
    "their own, dqn_vdn, dqn_qmix and dqn_recurrent (--marl-algorithms dqn_qmix; hyperparameters under their name, "
    '{{"dqn_recurrent": {{"recurrent_size": 64}}}}); this run is {name}'
)


class MovedOptions:
    """What ``dqn`` and its variants inherit until 0.3.0: ``DQN(scenario, {"value_mixing": "vdn"}, seed)`` builds
    the variant the deprecated keys select, and ``without_moved`` drops those its config does not take, warning."""

    name: str
    Config: type

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        hyperparameters = args[1] if len(args) > 1 else kwargs.get("hyperparameters", {})
        asked_dqn = cls.name == "dqn" and any(key in hyperparameters for key in MOVED)
        instance = super().__new__((moved_variant(hyperparameters) if asked_dqn else None) or cls)
        instance.moved_from_dqn = asked_dqn
        return instance

    def without_moved(self, hyperparameters: Mapping[str, Any]) -> Mapping[str, Any]:
        """Where ``dqn`` was given ``MOVED`` keys: the hyperparameters less those this variant's config does not
        take, with a warning saying what to write instead. A variant given them by its own name keeps them all (its
        own, or unknown to it)."""
        if not getattr(self, "moved_from_dqn", False):
            return hyperparameters
        given = {key: hyperparameters[key] for key in MOVED if key in hyperparameters}
        text = " and ".join(f"{key} = {value!r}" for key, value in given.items())
        verb = "is" if len(given) == 1 else "are"
        warnings.warn(MOVED_WARNING.format(given=f"{text} {verb}", name=self.name), DeprecationWarning, stacklevel=3)
        kept = {field.name for field in dataclasses.fields(self.Config)}
        return {key: value for key, value in hyperparameters.items() if key not in given or key in kept}


def moved_variant(hyperparameters: Mapping[str, Any]) -> type | None:
    """The variant ``dqn``'s deprecated keys select (``value_mixing`` "vdn" / "qmix", ``recurrent_size`` > 0), or
    None for ``dqn`` itself."""
    mixing, memory = hyperparameters.get("value_mixing", "none"), hyperparameters.get("recurrent_size", 0)
    if memory and mixing != "none":
        raise ValueError(f"dqn: recurrent_size and value_mixing = {mixing!r} do not combine (pick one variant)")
    if memory:
        from .dqn_recurrent import RecurrentDQN

        return RecurrentDQN
    if mixing != "none":
        from .dqn_mixing import MIXED

        if mixing not in MIXED:
            raise ValueError(f"dqn: value_mixing must be 'none', 'vdn' or 'qmix' (got {mixing!r})")
        return MIXED[mixing]
    return None
