"""Reading a campaign file: bounded, then YAML-checked, then validated, then cross-checked."""

from __future__ import annotations

import typing
from pathlib import Path

import yaml
from pydantic import ValidationError

from orchestrator.config import yaml_bounds
from orchestrator.config.campaign import CampaignConfig
from orchestrator.config.checks import cross_checks
from orchestrator.config.yaml_errors import Marks, describe_errors, dotted, marks_of, walk
from orchestrator.errors import UserInputError

# A campaign file is a few kB; a long grid some tens. Beyond this it is not a campaign file.
MAX_CAMPAIGN_BYTES = 1_000_000


def load_campaign(path: str | Path, *, check_files: bool = True) -> CampaignConfig:
    """Read and validate a campaign file. Raises UserInputError listing every problem found.

    With ``check_files`` the estimator checkpoint must exist. Nothing is written or opened
    besides the file itself.
    """
    file = Path(path)
    shown = str(path)
    try:
        with file.open("rb") as stream:  # bounded: /dev/zero or a huge file is not a campaign
            raw = stream.read(MAX_CAMPAIGN_BYTES + 1)
        if len(raw) > MAX_CAMPAIGN_BYTES:
            raise UserInputError(
                f"{shown}: more than {MAX_CAMPAIGN_BYTES // 1_000_000} MB; a campaign file is "
                "a few kilobytes of YAML"
            )
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise UserInputError(f"{shown}: campaign file not found") from None
    except IsADirectoryError:
        raise UserInputError(f"{shown}: is a folder, expected a campaign YAML file") from None
    except UnicodeDecodeError:
        raise UserInputError(f"{shown}: not a text file (expected UTF-8 YAML)") from None
    except OSError as exc:
        raise UserInputError(f"{shown}: cannot read the file ({exc.strerror})") from None
    config = parse_campaign(text, shown)
    config._source = file
    if check_files:
        ckpt = config.estimator_checkpoint_path()
        if not ckpt.is_file():
            marks = marks_of(text)
            given = ("estimator", "checkpoint") in marks.key_line
            line = marks.line_for(("estimator", "checkpoint")) or 1
            default = "" if given else f" (not given: the default {config.estimator_name!r})"
            raise UserInputError(
                f"{shown}:{line}: estimator.checkpoint{default}: no checkpoint file at {ckpt}"
            )
    return config


def parse_campaign(text: str, where: str = "<campaign>") -> CampaignConfig:
    """Validate campaign YAML text; ``where`` names it in messages (normally the file path).

    No file is checked (a checkpoint path is relative to a file this text may not have).
    """
    try:
        node = yaml_bounds.compose(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 1
        problem = exc.problem or exc.context or "malformed YAML"
        raise UserInputError(f"{where}:{line}: not valid YAML: {problem}") from None
    except yaml.YAMLError as exc:
        raise UserInputError(f"{where}: not valid YAML: {exc}") from None
    if node is None:
        raise UserInputError(f"{where}:1: the file is empty, expected a campaign mapping")
    if not isinstance(node, yaml.MappingNode):
        raise UserInputError(
            f"{where}:{node.start_mark.line + 1}: expected a mapping of campaign fields "
            f"(name:, tentacle:, rig:, ...) at the top level"
        )
    marks = Marks()
    problems = [f"{where}:{line}: {msg}" for line, msg in walk(node, (), marks)]
    if problems:
        raise UserInputError(_join(problems))
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:  # e.g. a tag safe_load cannot construct
        raise UserInputError(f"{where}: not valid YAML: {exc}") from None
    try:
        config = CampaignConfig.model_validate(data)
    except ValidationError as exc:
        raise UserInputError(_join(describe_errors(exc, marks, where))) from None
    cross = cross_checks(config)
    if cross:
        raise UserInputError(
            _join(
                f"{where}:{marks.line_for(path) or 1}: {dotted(path)}: {msg}" for path, msg in cross
            )
        )
    return config


def _join(lines: typing.Iterable[str]) -> str:
    items = list(lines)
    return items[0] if len(items) == 1 else "\n".join(items)


def config_from_stored(yaml_text: str, where: str = "<stored campaign>") -> CampaignConfig:
    """Rebuild the config from the YAML text a database stored (no file checks)."""
    config: CampaignConfig = parse_campaign(yaml_text, where)
    return config
