"""Collects algorithms and scenarios from entry points and registration hooks, isolating broken plugins.

A plugin that fails to import, raises, or returns something that is not a spec becomes one ``RegistrationError``
sentence naming the entry point (or hook implementation) and its distribution; the others are still registered.
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import metadata
from typing import Any

from .spec import AlgorithmSpec, ScenarioSpec

ALGORITHM_GROUP = "pytest_marl.algorithms"
SCENARIO_GROUP = "pytest_marl.scenarios"

_KINDS = {"algorithm": AlgorithmSpec, "scenario": ScenarioSpec}


@dataclasses.dataclass(frozen=True)
class RegistrationError:
    source: str
    """Where the registration came from: the entry point and its distribution, or the hook's plugin."""
    message: str
    """One sentence: what went wrong, naming the source."""


@dataclasses.dataclass
class Registry:
    algorithms: dict[str, AlgorithmSpec] = dataclasses.field(default_factory=dict)
    scenarios: dict[str, ScenarioSpec] = dataclasses.field(default_factory=dict)
    sources: dict[tuple[str, str], str] = dataclasses.field(default_factory=dict)
    errors: list[RegistrationError] = dataclasses.field(default_factory=list)

    def add(self, kind: str, registered: Any, source: str) -> None:
        """Register what a source returned: a spec, a list of specs, or a zero-argument callable returning those."""
        spec_type = _KINDS[kind]
        if callable(registered) and not isinstance(registered, spec_type):
            try:
                registered = registered()
            except Exception as exc:  # a broken plugin must not stop the others
                self._error(source, f"{source} raised {type(exc).__name__} while registering: {exc}")
                return
        if registered is None:
            return
        items = registered if isinstance(registered, (list, tuple)) else [registered]
        for item in items:
            if not isinstance(item, spec_type):
                self._error(
                    source,
                    f"{source} returned {_describe(item)}, not a pytest_marl.{spec_type.__name__} (or a list of them)",
                )
                continue
            key = item.name if kind == "algorithm" else item.id
            table = self.algorithms if kind == "algorithm" else self.scenarios
            if key in table:
                first = self.sources[(kind, key)]
                if first != source:
                    self._error(
                        source, f"{kind} {key!r} from {source} is already registered by {first}; kept the first"
                    )
                continue
            table[key] = item
            self.sources[(kind, key)] = source

    def _error(self, source: str, message: str) -> None:
        self.errors.append(RegistrationError(source, message))

    def load_entry_points(self) -> Registry:
        for group, kind in ((ALGORITHM_GROUP, "algorithm"), (SCENARIO_GROUP, "scenario")):
            for entry_point in sorted(metadata.entry_points(group=group), key=lambda ep: ep.name):
                source = describe_entry_point(entry_point, group)
                try:
                    loaded = entry_point.load()
                except Exception as exc:  # ImportError, SyntaxError, an exception at import time...
                    self._error(source, f"{source} failed to import: {type(exc).__name__}: {exc}")
                    continue
                self.add(kind, loaded, source)
        return self


def describe_entry_point(entry_point: metadata.EntryPoint, group: str) -> str:
    dist = getattr(entry_point, "dist", None)
    owner = f"distribution {dist.metadata['Name']} {dist.version}" if dist is not None else "an unknown distribution"
    return f"entry point '{entry_point.name} = {entry_point.value}' (group {group}) of {owner}"


def _describe(item: Any) -> str:
    text = repr(item)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} (a {type(item).__name__})"


@functools.cache
def default_registry() -> Registry:
    """Entry points only: what ``pytest_marl.make_env`` sees outside pytest (no conftest hooks)."""
    return Registry().load_entry_points()
