"""The recipes as Hydra apps: sweeps that go on past a bad point, and a ``--help`` that describes the fields.

* :func:`sweep_job` (under ``@hydra.main``): a recipe refuses bad input with one line and
  exit status 2 (:func:`~parkour_torchrl.utils.recipe_main.exit_on_config_error`). In a single
  run that ends the process; in a multirun (``-m algo.lr=-1,0.001``) it would end the
  whole sweep, since ``SystemExit`` is not an ``Exception`` and Hydra's launcher lets it
  through. Under ``-m`` the job's line is printed as before and the job returns a
  :class:`FailedJob`, so that Hydra launches the next point. A stop by Ctrl-C or SIGTERM
  still ends the sweep.
* :class:`SweepReport` (a Hydra callback, ``hydra.callbacks`` of each recipe's config):
  at the end of a multirun, one line naming the failed jobs, and the sweep's exit status
  (the largest of theirs: 2 for bad input, 1 for a run that could not go on).
* :func:`recipe_help` (the ``${recipe_help:}`` resolver of ``conf/hydra/help/recipe.yaml``):
  the recipe's ``--help``: what it does (its module docstring's summary and example
  commands), the config groups it composes (only those) with their options, and every
  field with its value, the comment the YAML gives it (else its config dataclass's
  description), and the values its dataclass's rule allows.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import sys
import textwrap
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from parkour_torchrl.utils.config import field_docs, field_rules

__all__ = ["FailedJob", "SweepReport", "in_multirun", "recipe_help", "register_recipe_help", "sweep_job"]

#: A signal's exit status (128 + its number, :func:`~parkour_torchrl.utils.signals.interrupted_exit_status`)
#: and up: these end a sweep as they end a run.
_SIGNAL_EXIT_FROM = 128


def in_multirun() -> bool:
    """Whether this process runs a job of a Hydra multirun (``-m``/``--multirun``).

    Examples:
        >>> in_multirun()  # outside any Hydra app
        False
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return False
    return HydraConfig.get().mode == RunMode.MULTIRUN


@dataclasses.dataclass(frozen=True)
class FailedJob:
    """What a sweep's job returns instead of exiting: its exit status and the line it printed.

    Examples:
        >>> FailedJob(2, "ppo_teacher: error: algo.lr must be a finite number > 0, got -1").status
        2
    """

    status: int
    error: str | None = None


#: The last ``<program>: error: ...`` line a recipe printed (:func:`report_error`): the failed job's reason.
_last_error: list[str] = []


def report_error(program: str, message: str) -> str:
    """Prints ``<program>: error: <message>`` on stderr (the recipes' one line) and returns it."""
    line = f"{program}: error: {message}"
    print(line, file=sys.stderr)
    _last_error[:] = [line]
    return line


def sweep_job(main: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """A recipe's Hydra ``main`` whose bad input fails only its own job of a multirun.

    Put it under ``@hydra.main``. Outside a multirun it changes nothing. In a multirun a
    ``SystemExit`` with a status below 128 (bad input, 2; a run that cannot go on, 1) is
    turned into a returned :class:`FailedJob`: the job's one line is already on stderr,
    and Hydra goes on to the next job; :class:`SweepReport` sums them up at the end.
    Signals (128 + the signal's number) still end the sweep.

    Examples:
        >>> @sweep_job
        ... def main(cfg):
        ...     raise SystemExit(2)
        >>> main({})  # not a multirun: the recipe exits as before
        Traceback (most recent call last):
        ...
        SystemExit: 2
    """

    @functools.wraps(main)  # Hydra finds the recipe's config path through __wrapped__
    def job(cfg: Any) -> Any:
        _last_error.clear()
        try:
            return main(cfg)
        except SystemExit as stop:
            status = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
            if not status or status >= _SIGNAL_EXIT_FROM or not in_multirun():
                raise
            return FailedJob(status, _last_error[0] if _last_error else None)

    return job


try:
    from hydra.experimental.callback import Callback as _Callback
except ImportError:  # pragma: no cover - hydra is a dependency of the recipes only
    _Callback = object


class SweepReport(_Callback):
    """Hydra callback: after a multirun, names the jobs that failed (:class:`FailedJob`) and exits with their status.

    Each recipe's config lists it (``hydra.callbacks.sweep_report``). A sweep whose jobs
    all ran leaves Hydra's exit status (0) alone; otherwise one line on stderr, e.g.
    ``ppo_teacher: 1 of 2 sweep jobs failed: #0 (algo.lr=-1): ppo_teacher: error: ...``,
    and exit status 2 if any job had bad input (else 1). With a launcher that runs jobs
    in other processes, the jobs' own lines are what is left (the callback sees their
    returns only in-process, Hydra's basic launcher).

    Examples:
        >>> from types import SimpleNamespace
        >>> report = SweepReport()
        >>> report.on_multirun_start(config=None)
        >>> done = SimpleNamespace(status=SimpleNamespace(name="COMPLETED"), overrides=["algo.lr=-1"],
        ...                        return_value=FailedJob(2, "demo: error: algo.lr must be > 0"),
        ...                        hydra_cfg={"hydra": {"job": {"num": 0, "name": "demo"}}})
        >>> report.on_job_end(config=None, job_return=done)
        >>> report.on_multirun_end(config=None)
        Traceback (most recent call last):
        ...
        SystemExit: 2
    """

    def __init__(self) -> None:
        self.jobs: list[list[str]] = []  # every job's overrides
        self.failed: list[tuple[Any, list[str], FailedJob]] = []
        self.program = Path(sys.argv[0]).stem

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        self.jobs, self.failed = [], []

    def on_job_end(self, config: Any, job_return: Any, **kwargs: Any) -> None:
        self.jobs.append(list(job_return.overrides or []))
        # a job that raised holds its exception, which reading return_value re-raises: Hydra reports it itself
        if getattr(job_return.status, "name", None) != "COMPLETED":
            return
        result = job_return.return_value
        if isinstance(result, FailedJob):
            job = (job_return.hydra_cfg or {}).get("hydra", {}).get("job", {})
            self.program = job.get("name", self.program)
            self.failed.append((job.get("num", "?"), list(job_return.overrides or []), result))

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        if not self.failed:
            return
        shared = set.intersection(*(set(o) for o in self.jobs)) if len(self.jobs) > 1 else set()
        jobs = "; ".join(f"#{num} ({' '.join(o for o in overrides if o not in shared)})"
                         + (f": {failed.error}" if failed.error else "") for num, overrides, failed in self.failed)
        print(f"{self.program}: {len(self.failed)} of {len(self.jobs)} sweep jobs failed: {jobs}", file=sys.stderr)
        raise SystemExit(max(failed.status for _, _, failed in self.failed))


# --- --help ---------------------------------------------------------------------------------

#: What :func:`register_recipe_help` was given: the recipe's docstring and its sections.
_help: dict[str, Any] = {"doc": None, "sections": {}}


def register_recipe_help(doc: str | None, sections: Mapping[str, Any] | None = None) -> None:
    """Registers the ``${recipe_help:}`` resolver, with what this recipe's ``--help`` says.

    Args:
        doc: the recipe's module docstring: its first paragraph and its example commands
            open the help.
        sections: dotted prefix (``""``: the top level) -> the config dataclass of the
            fields under it, or a tuple of them (a group's options: ``model``)
            (``{"": TeacherRunConfig, "algo": PPOConfig, "env": ParkourEnvConfig}``,
            :data:`~parkour_torchrl.configs.RECIPE_SECTIONS`): each field's description
            (its docstring's ``Args:``, :func:`~parkour_torchrl.utils.config.field_docs`),
            where the YAML gives none, and the phrase of its rule
            (:func:`~parkour_torchrl.utils.config.field_rules`: ``an integer >= 1``) as its
            allowed values.
    """
    from omegaconf import OmegaConf

    _help["doc"], _help["sections"] = doc, dict(sections or {})
    if not OmegaConf.has_resolver("recipe_help"):
        OmegaConf.register_new_resolver("recipe_help", lambda *, _root_: recipe_help(_root_))


def _section_help(sections: Mapping[str, Any]) -> tuple[dict[str, str], dict[str, Callable[[Any], str | None]]]:
    # dotted field -> its description and its rule, from each section's dataclass (the first that has one)
    docs: dict[str, str] = {}
    rules: dict[str, Callable[[Any], str | None]] = {}
    for prefix, classes in sections.items():
        dot = f"{prefix}." if prefix else ""
        for cls in classes if isinstance(classes, tuple) else (classes,):
            for name, text in field_docs(cls).items():
                if text:
                    docs.setdefault(dot + name, text)
            if dataclasses.is_dataclass(cls):
                for name, check in field_rules(cls).items():
                    rules.setdefault(dot + name, check)
    return docs, rules


class _Bad:  # a value that every rule refuses, so that the rule says what it allows
    def __repr__(self) -> str:
        return "?"


def allowed_values(rule: Callable[[Any], str | None]) -> str | None:
    """The phrase a rule uses for what it allows (``positive_int`` -> ``an integer >= 1``).

    Examples:
        >>> from parkour_torchrl.utils.config import one_of, optional, positive_int
        >>> allowed_values(optional(positive_int)), allowed_values(one_of("csv", "wandb"))
        ('an integer >= 1 or null', "one of ('csv', 'wandb')")
    """
    try:
        return rule(_Bad())
    except Exception:  # a rule written for its own field's type
        return None


_KEY = re.compile(r"^(\s*)([A-Za-z_][\w-]*)\s*:(.*)$")


def _split_comment(rest: str) -> tuple[str, str | None, int]:
    # the first " #" outside quotes starts the comment; returns (value, comment, its column in `rest`)
    quote = None
    for i, ch in enumerate(rest):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or rest[i - 1].isspace()):
            return rest[:i].rstrip(), rest[i + 1:].strip(), i
    return rest.rstrip(), None, -1


def yaml_comments(path: str | Path, prefix: str = "") -> dict[str, str]:
    """The comment on each key of a YAML config file, by dotted key (``algo.lr``).

    A key's comment is the one on its line, with the comment-only lines below it that
    start in the same column (a comment continued over several lines), or else the
    comment-only lines right above it (not the file's opening comment, which is about
    the file).

    Examples:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.yaml"
        >>> _ = p.write_text("# a file\\nalgo:\\n  lr: 0.1   # the step size,\\n"
        ...                  "            # halved on plateaus\\n  # the seed\\n  seed: 0\\n")
        >>> yaml_comments(p)
        {'algo.lr': 'the step size, halved on plateaus', 'algo.seed': 'the seed'}
    """
    return {key: text for key, text in _key_comments(path, prefix).items() if text}


def _key_comments(path: str | Path, prefix: str = "") -> dict[str, str | None]:
    # every key the file sets, with its comment (None: set without one)
    comments: dict[str, str | None] = {}
    stack: list[tuple[int, str]] = []
    last: tuple[str, int] | None = None  # the key a comment-only line may continue, and its comment's column
    above: list[str] = []  # comment-only lines since the last key or blank line
    first_block = True  # the file's opening comment
    for line in Path(path).read_text().splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            column = len(line) - len(line.lstrip())
            if last is not None and column == last[1]:
                comments[last[0]] = f"{comments[last[0]]} {stripped[1:].strip()}"
            else:
                last = None
                if not first_block:
                    above.append(stripped[1:].strip())
            continue
        match = _KEY.match(line)
        first_block = False
        if not match:  # a list item, a blank line
            last, above = None, []
            continue
        indent, key, rest = len(match[1]), match[2], match[3]
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, key))
        dotted = prefix + ".".join(k for _, k in stack)
        _, comment, column = _split_comment(rest)
        column = len(line) - len(rest) + column
        if comment:
            comments[dotted] = comment
            last = (dotted, column)
        else:
            comments[dotted] = " ".join(above) if above and rest.strip() else None
            last = None
        above = []
    return comments


def _group_file_chain(conf: Path, group: str, choice: str) -> list[Path]:
    # a group option and the options of the same group its defaults list names (algo/small.yaml: paper), base first
    path = conf / group / f"{choice}.yaml"
    if not path.is_file():
        return []
    bases: list[Path] = []
    in_defaults = False
    for line in path.read_text().splitlines():
        if re.match(r"^defaults\s*:", line):
            in_defaults = True
            continue
        if in_defaults:
            item = re.match(r"^\s+-\s*([\w-]+)\s*$", line)
            if item and item[1] != "_self_":
                bases += _group_file_chain(conf, group, item[1])
            elif not line.startswith((" ", "\t")):
                in_defaults = False
    return [*bases, path]


def _leaves(cfg: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for key, value in cfg.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out += _leaves(value, f"{name}.")
        else:
            out.append((name, value))
    return out


def _show(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_show(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{_show(v)}" for k, v in value.items()) + "}"
    return str(value)


def _config_dir(root: Any) -> Path | None:
    from omegaconf import OmegaConf

    for source in OmegaConf.select(root, "hydra.runtime.config_sources", default=None) or []:
        if source.get("provider") == "main" and str(source.get("schema")) == "file":
            return Path(str(source.get("path")))
    return None


def _summary(doc: str | None, program: str) -> str:
    # the docstring's first line and its block of example commands (the indented lines right after it)
    if not doc:
        return f"{program}"
    paragraphs = textwrap.dedent(doc).strip().split("\n\n")
    head = [paragraphs[0].strip()]
    if len(paragraphs) > 1 and paragraphs[1].startswith((" ", "python", "torchrun")):
        head.append(textwrap.indent(textwrap.dedent(paragraphs[1]).strip("\n"), "  "))
    return "\n\n".join(head)


def recipe_help(root: Any, width: int = 110) -> str:
    """The text of a recipe's ``--help`` for its composed config ``root`` (the ``hydra`` node included).

    Hydra's own help lists every folder of ``conf/`` as a config group and prints the
    config without its comments; this lists the groups the recipe composes (Hydra's
    ``runtime.choices``), each field with its value, its comment in the YAML files the
    recipe composes (the recipe's own file last, as Hydra merges them) or else its
    description in its section's dataclass, and its allowed values (:func:`register_recipe_help`).
    """
    from omegaconf import OmegaConf

    program = OmegaConf.select(root, "hydra.job.name", default=None) or Path(sys.argv[0]).stem
    choices = {k: v for k, v in (OmegaConf.select(root, "hydra.runtime.choices", default=None) or {}).items()
               if not str(k).startswith("hydra")}
    conf = _config_dir(root)
    comments: dict[str, str] = {}
    options: dict[str, list[str]] = {}
    if conf is not None:
        files = []
        for group, choice in choices.items():
            options[group] = sorted(p.stem for p in (conf / group).glob("*.yaml"))
            files += [(path, f"{group}.") for path in _group_file_chain(conf, group, str(choice))]
        own = conf / f"{OmegaConf.select(root, 'hydra.job.config_name', default=program)}.yaml"
        files += [(own, "")] if own.is_file() else []
        for path, prefix in files:  # in Hydra's merge order: a file that sets a key again without a comment
            for key, text in _key_comments(path, prefix).items():  # drops the earlier one (another value)
                if text:
                    comments[key] = text
                else:
                    comments.pop(key, None)
    docs, rules = _section_help(_help["sections"])
    job = {k: v for k, v in root.items() if k != "hydra"}
    try:
        values = OmegaConf.to_container(OmegaConf.create(job), resolve=True)
    except Exception:  # an interpolation that needs the run (a resolver of the job): show it unresolved
        values = OmegaConf.to_container(OmegaConf.create(job), resolve=False)

    lines = [_summary(_help["doc"], program), ""]
    if choices:
        lines += ["== Config groups (group=option) ==", ""]
        for group, choice in choices.items():
            lines.append(f"  {group}: {', '.join(options.get(group) or [str(choice)])}  (selected: {choice})")
        lines.append("")
    lines += ["== Fields (field=value; a sweep: -m field=a,b) ==", ""]
    undescribed = []
    for name, value in _leaves(values):
        words = comments.get(name) or docs.get(name)  # the YAML says why a value departs, the dataclass what it is
        rule = rules.get(name)
        allowed = allowed_values(rule) if rule is not None else None
        if words is None and allowed is None:
            undescribed.append(name)
            continue
        text = " ".join(part for part in (words, f"[{allowed}]" if allowed else None) if part)
        first = f"  {name}={_show(value)}"
        lines += textwrap.wrap(text, width=width, initial_indent=f"{first:<40} ", subsequent_indent=" " * 43,
                               break_on_hyphens=False) if len(first) < 40 else \
            [first, *textwrap.wrap(text, width=width, initial_indent=" " * 6, subsequent_indent=" " * 6)]
    if undescribed:
        lines += ["", *textwrap.wrap("Also (see the YAML files in conf/ or --cfg job for their values): "
                                     + ", ".join(undescribed), width=width, initial_indent="  ",
                                     subsequent_indent="  ")]
    lines += ["", "--cfg job prints the composed config; --hydra-help lists Hydra's own flags. With -m (--multirun)",
              "each combination is a job; a job refused for bad input prints its line and the sweep goes on."]
    # the text becomes Hydra's help template, a string.Template: a literal $ must be doubled
    return "\n".join(lines).replace("$", "$$")
