"""Command lines generated from the frozen config dataclasses.

Every field of a (nested) config becomes a flag named by its dotted path, e.g.
`--ddpg.batch_size 64` or `--env.camera.image_size 32`. Tuples take comma-separated values
(`--net.hidden 64,32`), booleans take true/false. A preset supplies the starting values;
flags override them. `--help` lists every flag with its paper default.

`Command` is the one way a `main` is written: the flags that several commands share (`--run`,
`--out`, `--blocks`, `--time-limit`) are defined here once, with one rule each, and errors
end a command one way: bad input (ConfigError, raised before anything compiles) prints one
line and exits with status 2, a missing or corrupt run (CheckpointError, and what else a
command names as a failure of its run) prints one line and returns 1. Nothing else is caught,
so a bug keeps its traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import typing
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from wce_mjx.blocks import ObjectSetError
from wce_mjx.checkpoints import CheckpointError
from wce_mjx.config import ConfigError


class ArgumentParser(argparse.ArgumentParser):
    """argparse.ArgumentParser whose errors print the message and a pointer to --help, not
    the whole usage first (the generated flags make that ~60 lines before the one that
    matters)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (`{self.prog} --help` lists every flag "
                     f"and its default)\n")


def _fields(cls: type, prefix: str = "") -> Iterator[tuple[str, type, Any]]:
    """(dotted name, type, default) of every leaf field of a dataclass, depth first."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        name = prefix + f.name
        if dataclasses.is_dataclass(tp):
            yield from _fields(tp, name + ".")
        else:
            yield name, tp, default


def _parser_for(tp: type, name: str) -> Callable[[str], Any]:
    origin = typing.get_origin(tp)
    if tp is bool:
        def parse_bool(s: str) -> bool:
            if s.lower() in ("1", "true", "yes", "on"):
                return True
            if s.lower() in ("0", "false", "no", "off"):
                return False
            raise argparse.ArgumentTypeError(f"--{name}: expected true/false, got {s!r}")
        return parse_bool
    if origin is tuple:
        (elem, *_rest) = typing.get_args(tp)
        conv = _parser_for(elem, name)
        return lambda s: tuple(conv(x) for x in s.split(",") if x.strip())
    if tp in (int, float, str):
        def parse(s: str, tp=tp) -> Any:
            try:
                return tp(s)
            except ValueError as e:
                raise argparse.ArgumentTypeError(
                    f"--{name}: expected {tp.__name__}, got {s!r}") from e
        return parse
    raise TypeError(f"unsupported config field type {tp} for {name}")


def _fmt(v: Any) -> str:
    return ",".join(map(str, v)) if isinstance(v, tuple) else str(v)


def add_config_args(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = ()
                    ) -> None:
    """Add one `--dotted.name` flag per leaf field of `cls` (default None = keep preset)."""
    group = parser.add_argument_group(f"{cls.__name__} fields (paper defaults)")
    for name, tp, default in _fields(cls):
        if name in skip:
            continue
        group.add_argument(f"--{name}", dest=name, type=_parser_for(tp, name), default=None,
                           metavar="A,B,..." if typing.get_origin(tp) is tuple
                           else tp.__name__.upper(),
                           help=f"default {_fmt(default)}")


def replace_path(cfg: Any, path: str, value: Any) -> Any:
    """dataclasses.replace on a dotted path of nested frozen dataclasses."""
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(cfg) or head not in {f.name for f in dataclasses.fields(cfg)}:
        raise ConfigError(f"{path}: unknown config field")
    if rest:
        return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value)})
    return dataclasses.replace(cfg, **{head: value})


def overrides(args: argparse.Namespace, cls: type, skip: tuple[str, ...] = ()
              ) -> dict[str, Any]:
    """The config flags the user actually gave, by dotted name (except `skip`)."""
    names = {n for n, _, _ in _fields(cls)} - set(skip)
    return {k: v for k, v in vars(args).items() if k in names and v is not None}


def apply(cfg: Any, values: Mapping[str, Any]) -> Any:
    for path, value in values.items():
        cfg = replace_path(cfg, path, value)
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-able dict of a config (tuples become lists)."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type, data: Mapping[str, Any]) -> Any:
    """Rebuild a config from `to_dict` output; unknown keys raise ConfigError."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"unknown config fields for {cls.__name__}: {sorted(unknown)}")
    kwargs = {}
    for k, v in data.items():
        tp = hints[k]
        if dataclasses.is_dataclass(tp):
            kwargs[k] = from_dict(tp, v)
        elif typing.get_origin(tp) is tuple:
            kwargs[k] = tuple(v)
        else:
            kwargs[k] = v
    return cls(**kwargs)


# ----------------------------------------------------------------------------- commands


class Command:
    """A command line: its parser, the shared flags it takes, and `run`, which turns errors
    into exit statuses (module docstring). Build it, add flags, then `run(body, argv)`."""

    def __init__(self, prog: str, description: str, **kwargs: Any):
        self.parser = ArgumentParser(prog=prog, description=description, **kwargs)
        self.prog = prog

    def add(self, *args: Any, **kwargs: Any) -> None:
        """A flag of this command alone (argparse's add_argument)."""
        self.parser.add_argument(*args, **kwargs)

    def add_configs(self, cls: type, skip: tuple[str, ...] = ()) -> None:
        """A flag per field of the config dataclass `cls` (`add_config_args`)."""
        add_config_args(self.parser, cls, skip)

    def add_run(self, default: str | None = "latest", several: bool = True,
                help: str = "") -> None:
        """--run: a trained run folder (a name under experiments/runs/, a path or 'latest');
        with `several`, a comma-separated list of runs of one experiment whose seeds are
        evaluated together (`params.load_runs`)."""
        what = ("run folder(s): a name under experiments/runs/, a path, or 'latest'"
                + ("; several, comma-separated, are seeds of one experiment evaluated "
                   "together" if several else ""))
        self.parser.add_argument("--run", default=default, required=default is None,
                                 help=f"{what}{'; ' + help if help else ''}")

    def add_out(self, help: str = "results folder (default experiments/results/<run>)"
                ) -> None:
        self.parser.add_argument("--out", default=None, help=help)

    def add_blocks(self, help: str = "object set file (docs/objects.md); default: the "
                                     "paper's 18 blocks (assets/blocks.json)") -> None:
        """--blocks PATH (see `objects`)."""
        self.parser.add_argument("--blocks", default=None, metavar="PATH", help=help)

    def add_time_limit(self, help: str) -> None:
        """--time-limit MIN (see `time_limit_s`)."""
        self.parser.add_argument("--time-limit", type=float, default=None, metavar="MIN",
                                 help=help)

    def parse(self, argv: list[str] | None) -> argparse.Namespace:
        return self.parser.parse_args(argv)

    def error(self, message: str) -> typing.NoReturn:
        self.parser.error(message)

    def run(self, body: Callable[[argparse.Namespace], int], argv: list[str] | None,
            failures: tuple[type[BaseException], ...] = ()) -> int:
        """Parse `argv` and return body(args): ConfigError or ObjectSetError (a bad object
        set file) -> one line, exit 2 (SystemExit);
        CheckpointError or one of `failures` -> one line on stderr, return 1."""
        args = self.parse(argv)
        try:
            return body(args)
        except (ConfigError, ObjectSetError) as e:
            self.parser.error(str(e))
        except (CheckpointError, *failures) as e:
            print(f"{self.prog}: error: {e}", file=sys.stderr)
            return 1


def time_limit_s(args: argparse.Namespace) -> float | None:
    """--time-limit in seconds (None when not given); ConfigError unless > 0 and finite."""
    minutes = getattr(args, "time_limit", None)
    if minutes is None:
        return None
    if not (minutes > 0 and math.isfinite(minutes)):
        raise ConfigError(f"--time-limit must be a number of minutes > 0, got {minutes}")
    return 60.0 * minutes


def objects(args: argparse.Namespace, given: dict[str, Any], field: str = "env.objects"
            ) -> dict[str, Any]:
    """The config overrides `given` with --blocks as the object set `field`. The one rule:
    --blocks and --env.objects together must name the same file, else ConfigError."""
    path = getattr(args, "blocks", None)
    if path is None:
        return given
    if field in given and Path(given[field]).resolve() != Path(path).resolve():
        raise ConfigError(f"--blocks ({path}) and --{field} ({given[field]}) name different "
                          f"object sets; give one of them")
    return {**given, field: path}
