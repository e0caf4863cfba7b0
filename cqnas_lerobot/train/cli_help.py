"""`cqnas-train --help`: one line per option, its text taken from the config classes' "Args:" entries.

draccus finds a field's help by scanning the class source for the first line that looks like `name: type`,
class docstring included: the docstring line `require_demos: Refuse a dataset in which no episode is
successful.` matches its pattern, and the "docstring below" it is then everything up to the next triple
quote, i.e. ~80 lines of the class body. Here a field's help is its entry in the Google-style "Args:" of the
class (or a base class) docstring, cut to one sentence; a field without one keeps draccus's comment (inline
or above, never the "docstring below"). Group descriptions are cut to one sentence too.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import re
from collections.abc import Sequence
from functools import cache

from draccus.help_formatter import SimpleHelpFormatter
from draccus.wrappers import DataclassWrapper
from draccus.wrappers import docstring as draccus_docstring
from draccus.wrappers.suppressing_argparse import SuppressingArgumentParser
from lerobot.configs import parser as lerobot_parser

MAX_HELP = 110  # characters of one option's help, so that a line fits a wide terminal
USAGE = "cqnas-train [--config_path=FILE] [--<option>=VALUE ...]"
ENTRY = re.compile(r"^(\s*)([\w][\w ,/]*?):\s+(\S.*)$")  # `name: text`, `a, b: text`, `a / b: text`
NAME = re.compile(r"^[A-Za-z_]\w*$")
SENTENCE_END = re.compile(r"(?<!e\.g)(?<!i\.e)(?<!etc)(?<!vs)(?<!\.)\.(?=\s|$)")  # not "..."


@cache
def args_entries(cls: type) -> dict[str, str]:
    """{field name: its text} from the entries of `cls`'s own docstring (continuation lines are indented
    deeper than the entry's name)."""
    entries: dict[str, list[str]] = {}
    current, indent = None, 0
    for line in (inspect.getdoc(cls) or "").splitlines():
        deeper = current is not None and line.strip() and len(line) - len(line.lstrip()) > indent
        match = None if deeper else ENTRY.match(line)  # `critic: ...` inside an entry's text is no entry
        names = [n.strip() for n in re.split(r"[,/]", match.group(2))] if match else []
        if deeper:
            current.append(line.strip())
        elif names and all(NAME.match(n) for n in names):
            current, indent = [match.group(3).strip()], len(match.group(1))
            for name in names:
                entries.setdefault(name, current)
        else:
            current = None
    return {name: " ".join(parts) for name, parts in entries.items()}


def one_sentence(text: str, limit: int = MAX_HELP) -> str:
    """The first sentence of `text` on one line, cut at a clause or word boundary past `limit`."""
    text = re.split(r";\s+[a-z]+_\w*: ", " ".join(text.split()))[0]  # `a: ...; b_c: ...`: a's part
    if end := SENTENCE_END.search(text):
        text = text[: end.start()]
    if len(text) <= limit:
        return text
    cut = max(text.rfind(sep, 0, limit) for sep in ("; ", ": ", " ("))
    cut = cut if cut > limit // 2 else text.rfind(" ", 0, limit)
    return text[: cut if cut > 0 else limit].rstrip(" ,;:") + " ..."


def _clean_comment(text: str) -> str:
    text = re.sub(r"type:\s*ignore(\[[^\]]*\])?", "", text or "")
    text = text.split("TODO")[0]
    return " ".join(text.replace("#", " ").split())


def field_help(cls: type, name: str) -> str:
    """The help of `cls.name`: an "Args:" entry of the class or a base; else draccus's comment."""
    for klass in inspect.getmro(cls):
        entries = args_entries(klass)
        if name in entries:
            return one_sentence(entries[name])
        for text in entries.values():  # `a: ...; b: ...` entries name a second field inside the text
            if inner := re.search(rf"(?:^|[;.(]\s*){re.escape(name)}: ([^;]+)", text):
                return one_sentence(inner.group(1))
    try:
        doc = _ORIGINAL(cls, name)
    except Exception:  # noqa: BLE001 - no help is better than a broken --help
        return ""
    return one_sentence(_clean_comment(doc.comment_inline) or _clean_comment(doc.comment_above))


def _attribute_docstring(cls: type, name: str) -> draccus_docstring.AttributeDocString:
    return draccus_docstring.AttributeDocString("", field_help(cls, name), "")


_ORIGINAL = draccus_docstring.get_attribute_docstring


@contextlib.contextmanager
def one_line_field_docs():
    """draccus's help lookups (fields, groups) answer with `field_help` inside."""
    draccus_docstring.get_attribute_docstring = _attribute_docstring
    try:
        yield
    finally:
        draccus_docstring.get_attribute_docstring = _ORIGINAL


class OneLineFormatter(SimpleHelpFormatter):
    """Each option on one line: `--name TYPE   help (default: value)`."""

    COLUMN = 44

    def _format_action(self, action: argparse.Action) -> str:
        invocation = self._format_action_invocation(action)
        text = " ".join((action.help or "").split())
        default = action.default
        if (
            action.option_strings
            and default not in (None, argparse.SUPPRESS)
            and action.help != argparse.SUPPRESS
        ):
            shown = str(default) if len(str(default)) <= 60 else str(default)[:57] + "..."
            text = f"{text} (default: {shown})".strip()
        return f"  {invocation:<{self.COLUMN}}  {text}".rstrip() + "\n"


CONFIG_PATH_HELP = "a JSON / YAML config: a preset, or a run's train_config.json"


def print_scoped_help(
    config_class: type,
    cli_args: Sequence[str],
    epilog: str = "",
    usage: str = USAGE,
    config_help: str = CONFIG_PATH_HELP,
) -> None:
    """LeRobot's scoped help (only the chosen `--policy.type` / `--env.type` listed), one line per option.
    draccus's `--<group> FILE` options ("Config file for dataset": a group read from its own file) are left
    out: they read like a second `--dataset` beside the `--dataset.*` options."""
    parser = SuppressingArgumentParser(formatter_class=OneLineFormatter, usage=usage, epilog=epilog)
    parser.add_argument("--config_path", type=str, help=config_help)
    with one_line_field_docs():
        lerobot_parser._register_scoped_actions(DataclassWrapper(config_class), parser, list(cli_args))
    for action in parser._actions:
        if (action.help or "").startswith("Config file for"):
            action.help = argparse.SUPPRESS
    seen = set()
    for group in parser._action_groups:  # one sentence each, said once (None: no empty line either)
        description = (group.description or "").strip()
        short = None if description.startswith("Args:") else one_sentence(description) or None
        group.description = short if short not in seen else None
        seen.add(short)
    parser.formatter_class = lambda prog: OneLineFormatter(prog, width=10_000)  # never wrap a line
    parser.print_help()
