"""Issue 14, item 4: model=dbfly_release is one override for evaluating the released checkpoint
(1024x1024 views unresized to the processor, fp16, free decoding, the release label preset, the
B,G,R colour order); item 3: the released settings.json's ClockSpeed."""
from types import SimpleNamespace

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from dbfly.cli.common import CONFIG_DIR


def eval_cfg(*overrides):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("eval_app", overrides=["model=dbfly_release", "model.path=/ckpt", *overrides])


@pytest.mark.parametrize("sim", ["procedural", "airsim"])
def test_dbfly_release_resolves_to_the_released_evaluation(sim):
    import torch

    from dbfly.model.factory import view_size
    from dbfly.model.loading import resolve_dtype

    cfg = eval_cfg(f"sim={sim}")
    assert cfg.policy.name == "vlm" and cfg.policy.decoding == "free" and cfg.policy.max_new_tokens == 256
    assert view_size(cfg) is None  # no resize before the processor
    assert resolve_dtype(cfg.model.dtype) == torch.float16
    assert cfg.deliberation.preset == "release" and dict(cfg.deliberation.overrides) == {}
    assert cfg.sim.color_order == "bgr" and cfg.eval.batch_size == 1
    if sim == "procedural":
        assert cfg.sim.image_size == 1024  # rendered at the released cameras' 1024x1024
    # the label thresholds of the run are the release preset's (15/45 deg, closed intervals)
    from dbfly.evaluation.from_config import label_thresholds
    from dbfly.deliberation import RELEASE

    assert label_thresholds(cfg) == RELEASE


def test_dbfly_release_views_reach_the_processor_unresized(monkeypatch):
    """The policy hands the 1024x1024 camera arrays to the processor as they are."""
    import dbfly.model.encoding as enc
    from dbfly.data.episode import Observation, Pose
    from dbfly.policy.base import StepInput
    from dbfly.policy.vlm import VLMPolicy
    from helpers import episode_from_waypoints, line

    seen = []

    class Stop(Exception):
        pass

    def capture(processor, messages, images, **kw):
        seen.extend(images)
        raise Stop

    monkeypatch.setattr(enc, "encode_example", capture)
    tok = SimpleNamespace(convert_tokens_to_ids=lambda t: 7, eos_token_id=7, pad_token_id=0)
    policy = VLMPolicy(None, SimpleNamespace(tokenizer=tok), "full", image_size=None)
    rng = np.random.default_rng(0)
    front, down = (rng.integers(0, 256, (1024, 1024, 3), dtype=np.uint8) for _ in range(2))
    ep = episode_from_waypoints(line((1, 0, 0)), (50, 0, 0))
    obs = Observation(front, down, Pose(ep.positions[0], ep.orientations[0]))
    with pytest.raises(Stop):
        policy.generate([StepInput(ep, obs, "corridor_centered", 0)])
    assert len(seen) == 2 and np.array_equal(seen[0], front) and np.array_equal(seen[1], down)


def test_procedural_bgr_views_are_the_rgb_views_reversed(tiny_bench):
    from dbfly.data.uav_vln_fov import load_episodes
    from dbfly.sim.procedural import ProceduralSimulator

    ep = load_episodes(tiny_bench, "test")[0]
    rgb = ProceduralSimulator(image_size=32).reset(ep)
    bgr = ProceduralSimulator(image_size=32, color_order="bgr").reset(ep)
    assert np.array_equal(bgr.front, rgb.front[..., ::-1]) and np.array_equal(bgr.down, rgb.down[..., ::-1])
    assert not np.array_equal(bgr.front, rgb.front)
