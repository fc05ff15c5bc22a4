"""The session's registry, filled through pytest's hooks, and ``pytest --marl-list``.

Every implementation of ``pytest_marl_register_<kind>s`` (the framework's own ``trylast`` one that reads the entry
points, any plugin's, any conftest's) is called through pluggy, one plugin at a time (``subset_hook_caller``), in
pluggy's priority order from lowest to highest, so that a plugin that raises becomes one ``RegistrationError`` and
the others still register, and a higher-priority plugin (a conftest) replaces a spec of the same name with a
``PytestMarlRegistrationWarning`` that names both sources.
"""

from __future__ import annotations

import warnings
from typing import Any

import pytest

from ..core.options import running_config
from ..core.registry import KINDS, RegistrationError, Registry, default_registry, spec_key
from .config import project_budget_table

BUILTIN_PLUGIN = "pytest_marl.plugin"
"""The module whose ``trylast`` hook implementations register the entry points."""
_ENTRY_POINTS = pytest.StashKey[Registry]()
_SESSION_REGISTRY = pytest.StashKey[Registry]()


class PytestMarlRegistrationWarning(pytest.PytestWarning):
    """A conftest or plugin replaced a registered algorithm, scenario or HPO method of the same name."""


def entry_point_registry(config: pytest.Config) -> Registry:
    """The entry points, read once per session."""
    if _ENTRY_POINTS not in config.stash:
        config.stash[_ENTRY_POINTS] = Registry().load_entry_points()
    return config.stash[_ENTRY_POINTS]


def build_registry(config: pytest.Config) -> Registry:
    """Everything registered through entry points and ``pytest_marl_register_*`` hooks (conftests included), built
    once per session; replacements are warned about once."""
    if _SESSION_REGISTRY in config.stash:
        return config.stash[_SESSION_REGISTRY]
    entry_points = entry_point_registry(config)
    registry = Registry()
    registry.errors.extend(entry_points.errors)
    registry.collisions.update(entry_points.collisions)  # until a hook registers the name and so settles it
    manager = config.pluginmanager
    for kind in KINDS:
        name = f"pytest_marl_register_{kind}s"
        plugins = [impl.plugin for impl in getattr(config.hook, name).get_hookimpls()]  # lowest priority first
        for owner in plugins:
            caller = manager.subset_hook_caller(name, remove_plugins=[p for p in plugins if p is not owner])
            source = f"hook {name} in {manager.get_name(owner)!r}"
            try:
                results = caller(config=config)
            except Exception as exc:  # a broken conftest must not hide the other plugins
                registry.errors.append(RegistrationError(source, f"{source} raised {type(exc).__name__}: {exc}"))
                continue
            for result in results:
                if getattr(owner, "__name__", None) == BUILTIN_PLUGIN:  # the entry points, each with its own source
                    for spec in registry.specs(kind, result, source):
                        registry.add(kind, spec, entry_points.sources[(kind, spec_key(spec))], replace=True)
                else:
                    registry.add(kind, result, source, replace=True)
    for replacement in registry.replacements:
        warnings.warn(PytestMarlRegistrationWarning(replacement.message), stacklevel=1)
    config.stash[_SESSION_REGISTRY] = registry
    return registry


def current_registry() -> Registry:
    """What a registered name means here: inside a pytest run, the session's registry (conftest registrations
    included, ``build_registry``); outside pytest, the entry points (``default_registry``)."""
    config = running_config()
    return default_registry() if config is None else build_registry(config)


def list_registry(config: pytest.Config) -> list[str]:
    """The lines ``pytest --marl-list`` prints."""
    registry = build_registry(config)
    lines = ["scenarios:"]
    for sid, spec in sorted(registry.scenarios.items()):
        opt_in = "; runs only when --marl-scenarios names it" if "example" in spec.tags else ""
        unable = sorted(name for name, algorithm in registry.algorithms.items() if not algorithm.acts_in(spec))
        actions = f"; {spec.action_space} actions" if spec.action_space != "discrete" or unable else ""
        if unable:
            actions += f", so no cases of {', '.join(unable)} (they act in {_kinds_they_act_in(registry, unable)})"
        lines.append(f"  {sid:<24} {spec.description}  [tags: {', '.join(spec.tags) or '-'}{opt_in}{actions}]")
    lines.append("algorithms:")
    for name, spec in sorted(registry.algorithms.items()):
        lines.append(f"  {name:<24} {spec.description}  [{', '.join(_capabilities(spec))}]")
    lines.append("HPO methods (learning algorithms only):")
    lines += [f"  {name:<24} {spec.description}" for name, spec in sorted(registry.hpo_methods.items())]
    lines.append("budgets:")
    lines += [f"  {b.name:<24} {b.line()}" for b in project_budget_table(config).values()]
    if registry.replacements:
        lines.append("replaced registrations:")
        lines += [f"  {replacement.message}" for replacement in registry.replacements]
    if registry.collisions:
        lines.append("names registered twice (the cases that use them fail):")
        lines += [f"  {collision.message}" for collision in registry.collisions.values()]
    if registry.errors:
        lines.append("broken registrations:")
        lines += [f"  {error.message}" for error in registry.errors]
    return lines


def _kinds_they_act_in(registry: Registry, names: list[str]) -> str:
    kinds = sorted({kind for name in names for kind in registry.algorithms[name].action_spaces})
    return f"{' and '.join(kinds)} action spaces only"


def _capabilities(spec: Any) -> list[str]:
    flags = ["learning" if spec.learns else "reference"]
    if spec.on_policy is not None:
        flags.append("on-policy" if spec.on_policy else "off-policy")
    if spec.asynchronous:
        flags.append("asynchronous")
    if not spec.deterministic:
        repeatable = getattr(spec, "repeatable_with", {})
        settings = ", ".join(f"{key} = {value!r}" for key, value in repeatable.items())
        flags.append("not deterministic under a seed" + (f" (repeatable with {settings})" if settings else ""))
    if spec.requires:
        flags.append(f"requires {', '.join(spec.requires)}")
    kinds = tuple(getattr(spec, "action_spaces", ("discrete",)))
    flags.append(f"{' and '.join(kinds)} actions" if len(kinds) > 1 else f"{kinds[0]} actions only")
    if getattr(spec, "variant_of", None):
        flags.append(f"a variant of {spec.variant_of}; runs only when --marl-algorithms names it")
    return flags
