"""Shared plumbing of the console scripts (each a Hydra app over conf/config.yaml)."""
from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any, Callable

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "conf")
log = logging.getLogger("dbfly")


def _register_resolvers() -> None:
    """${dbfly_run_name:${oc.select:run,''},DEFAULT}: a re-evaluation's directory is named after its job."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("dbfly_run_name"):
        from .run_names import run_name

        OmegaConf.register_new_resolver("dbfly_run_name", lambda run, default: run_name(run, str(default)))


_register_resolvers()


def split_command(argv: list[str], commands: tuple[str, ...], prog: str,
                  default: str | None = None) -> tuple[str | None, list[str]]:
    """`prog [CMD] overrides...` -> (CMD or `default`, overrides); Hydra's own flags pass through.
    Every app with subcommands parses them here (dbfly-data, dbfly-eval, dbfly-train)."""
    args = argv[1:]
    if args and not args[0].startswith("-") and "=" not in args[0]:
        cmd = args.pop(0)
        if cmd not in commands:
            sys.exit(f"{prog}: unknown command {cmd!r}; expected one of: {', '.join(commands)}")
        return cmd, args
    return default, args


def run_hydra(task: Callable, argv_rest: list[str], prog: str, extra_overrides: list[str],
              config_name: str = "config") -> Any:
    """Run ``task(cfg)`` as a Hydra app named ``prog`` with the given overrides."""
    import hydra

    # ours first: flags such as --cfg must follow overrides. Hydra's argparse reads the overrides as one
    # positional list, so `dbfly-train -m a=1,2` would split it after ours: -m/--multirun go last.
    multirun = [a for a in argv_rest if a in ("-m", "--multirun")]
    sys.argv = [prog] + extra_overrides + [a for a in argv_rest if a not in multirun] + multirun
    app = hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name=config_name)(task)
    return app()


def run_dir() -> Path:
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def write_json(path: Path, obj: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, default=str))
    return path


def install_renderer(cfg) -> None:
    """Procedural episodes carry scene.json: the reader renders their views lazily at the
    configured size (render_size: the same size the simulator renders in closed loop), once per
    state across jobs when data.render_store names a folder."""
    from ..sim.scene_io import install_renderer as install

    install(int(cfg.get("render_size") or cfg.data.image_size or 128), cfg.data.get("render_store"))


def check_recipe_model(cfg, prog: str) -> None:
    """A recipe names the model it is for (recipe_model): refuse it for another, whose stem and base it would not change."""
    recipe, model = cfg.get("recipe_name"), cfg.get("recipe_model")
    if model and cfg.model.name != model:
        raise SystemExit(f"{prog}: recipe={recipe} is the {model} model's embedded recipe (conv patch stem, dense "
                         f"pretraining); model={cfg.model.name} has neither: leave the recipe out")


def sampling_seed(cfg) -> int:
    """The data's seed (data.sampling_seed; 42, the paper's): rebalancing, validation slice and
    caps stay the same across training seeds."""
    return int(cfg.data.get("sampling_seed", 42))
