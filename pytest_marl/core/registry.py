"""The registry of algorithms, scenarios and HPO methods, filled from entry points and registration hooks, isolating
broken plugins.

A plugin that fails to import, raises, or returns something that is not a spec becomes one ``RegistrationError``
sentence naming the entry point (or hook implementation) and its distribution; the others are still registered.
Two entry points of different distributions registering the same name are a ``Collision``: the name is unusable
(the cases that use it fail, and ``lookup`` raises, with one line naming both sources) while every other name works;
the same entry point registering a name twice is an error. A registration hook
(a conftest or a plugin) may replace what an entry point or a lower-priority hook registered, and the replacement
is reported as a ``Replacement`` (the suite warns with both sources). ``pytest_marl.plugin.registration`` fills a
registry from pytest's hooks; ``default_registry`` is what code outside pytest sees (entry points only).
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import metadata
from typing import Any

from ..spec import AlgorithmSpec, HpoMethodSpec, ScenarioSpec

ALGORITHM_GROUP = "pytest_marl.algorithms"
SCENARIO_GROUP = "pytest_marl.scenarios"
HPO_METHOD_GROUP = "pytest_marl.hpo_methods"

KINDS = {"algorithm": AlgorithmSpec, "scenario": ScenarioSpec, "hpo_method": HpoMethodSpec}
"""Each kind of registration and its spec class; the hook of a kind is ``pytest_marl_register_<kind>s``."""
GROUPS = {"algorithm": ALGORITHM_GROUP, "scenario": SCENARIO_GROUP, "hpo_method": HPO_METHOD_GROUP}
"""The entry-point group of each kind."""


@dataclasses.dataclass(frozen=True)
class RegistrationError:
    source: str
    """Where the registration came from: the entry point and its distribution, or the hook's plugin."""
    message: str
    """One sentence: what went wrong, naming the source."""


@dataclasses.dataclass(frozen=True)
class Replacement:
    """A registration hook replaced a spec of the same name registered before it."""

    kind: str
    key: str
    source: str
    """Who registered the spec in use now."""
    replaced: str
    """Who had registered the one replaced."""

    @property
    def message(self) -> str:
        return f"{self.kind.replace('_', ' ')} {self.key!r} from {self.source} replaces the one from {self.replaced}"


@dataclasses.dataclass(frozen=True)
class Collision:
    """Two or more entry points registered the same name: which one a user meant cannot be told."""

    kind: str
    key: str
    sources: tuple[str, ...]
    specs: tuple[Any, ...]

    @property
    def message(self) -> str:
        return (
            f"{self.kind.replace('_', ' ')} {self.key!r} is registered by {' and by '.join(self.sources)}: the cases "
            "that use it fail until one of them is uninstalled or registers another name"
        )


def spec_key(spec: Any) -> str:
    """The name a spec is registered under: an algorithm's or HPO method's name, a scenario's id."""
    return spec.id if isinstance(spec, ScenarioSpec) else spec.name


@dataclasses.dataclass
class Registry:
    algorithms: dict[str, AlgorithmSpec] = dataclasses.field(default_factory=dict)
    scenarios: dict[str, ScenarioSpec] = dataclasses.field(default_factory=dict)
    hpo_methods: dict[str, HpoMethodSpec] = dataclasses.field(default_factory=dict)
    sources: dict[tuple[str, str], str] = dataclasses.field(default_factory=dict)
    errors: list[RegistrationError] = dataclasses.field(default_factory=list)
    replacements: list[Replacement] = dataclasses.field(default_factory=list)
    collisions: dict[tuple[str, str], Collision] = dataclasses.field(default_factory=dict)

    def collision(self, kind: str, key: str) -> Collision | None:
        """The collision of ``key``, or None when one source registered it."""
        return self.collisions.get((kind, key))

    def lookup(self, kind: str, key: str) -> Any:
        """The spec registered as ``key``; a ValueError naming the registered ones, or both sources of a collision."""
        table = self.table(kind)
        collision = self.collision(kind, key)
        if collision is not None:
            raise ValueError(collision.message)
        if key not in table:
            known = ", ".join(sorted(table)) or "none"
            noun, plural = {
                "scenario": ("scenario id", "scenarios"),
                "algorithm": ("algorithm", "algorithms"),
                "hpo_method": ("HPO method", "HPO methods"),
            }[kind]
            raise ValueError(f"unknown {noun} {key!r}: registered {plural} are {known}")
        return table[key]

    def table(self, kind: str) -> dict[str, Any]:
        return {"algorithm": self.algorithms, "scenario": self.scenarios, "hpo_method": self.hpo_methods}[kind]

    def specs(self, kind: str, registered: Any, source: str) -> list[Any]:
        """What a source returned, as a list of specs: a spec, a list of specs, or a zero-argument callable returning
        those; anything else is recorded as an error naming the source."""
        spec_type = KINDS[kind]
        if callable(registered) and not isinstance(registered, spec_type):
            try:
                registered = registered()
            except Exception as exc:  # a broken plugin must not stop the others
                self._error(source, f"{source} raised {type(exc).__name__} while registering: {exc}")
                return []
        if registered is None:
            return []
        items = registered if isinstance(registered, (list, tuple)) else [registered]
        good = []
        for item in items:
            if isinstance(item, spec_type):
                good.append(item)
            else:
                self._error(
                    source,
                    f"{source} returned {_describe(item)}, not a pytest_marl.{spec_type.__name__} (or a list of them)",
                )
        return good

    def add(self, kind: str, registered: Any, source: str, replace: bool = False) -> None:
        """Register what a source returned. A name already registered by the same source, or by another one when
        ``replace`` is False (entry points), is an error that keeps the first; with ``replace`` (a registration hook,
        called in priority order) the new spec wins and the replacement is recorded."""
        table = self.table(kind)
        for item in self.specs(kind, registered, source):
            key = spec_key(item)
            if key in table:
                first = self.sources[(kind, key)]
                if first == source:
                    if table[key] is not item:
                        self._error(source, f"{kind.replace('_', ' ')} {key!r} is registered twice by {source}")
                    continue
                if not replace:  # two entry points: neither is the one a user meant
                    known = self.collisions.get((kind, key))
                    sources = known.sources if known else (first,)
                    specs = known.specs if known else (table[key],)
                    self.collisions[(kind, key)] = Collision(kind, key, (*sources, source), (*specs, item))
                    continue
                self.collisions.pop((kind, key), None)  # a hook's registration settles which one is meant
                self.replacements.append(Replacement(kind, key, source, first))
            table[key] = item
            self.sources[(kind, key)] = source

    def _error(self, source: str, message: str) -> None:
        self.errors.append(RegistrationError(source, message))

    def load_entry_points(self) -> Registry:
        for kind, group in GROUPS.items():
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
