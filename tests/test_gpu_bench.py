"""The GPU check's code path, run on CPU with a scaled-down configuration (the real one needs a GPU)."""
import pytest
import torch

from dbfly.bench.gpu_bench import QWEN3VL_8B, build_config, bench_gpu, synthetic_sample

SMALL_TEXT = {"hidden_size": 64, "intermediate_size": 128, "num_hidden_layers": 2, "num_attention_heads": 2,
              "num_key_value_heads": 1, "head_dim": 32, "vocab_size": 151936,
              "rope_parameters": {"rope_type": "default", "rope_theta": 5e6, "mrope_interleaved": True,
                                  "mrope_section": [8, 4, 4]}}
SMALL_VISION = {"depth": 2, "hidden_size": 32, "intermediate_size": 64, "num_heads": 2, "out_hidden_size": 64,
                "deepstack_visual_indexes": [0, 1]}


def test_the_8b_configuration_has_the_published_size():
    from transformers import Qwen3VLForConditionalGeneration

    with torch.device("meta"):
        model = Qwen3VLForConditionalGeneration(build_config(QWEN3VL_8B))
    n = sum(p.numel() for p in model.parameters())
    assert 8.7e9 < n < 8.85e9, n  # Qwen3-VL-8B: 8.77B parameters


def test_synthetic_sample_is_shaped_like_a_real_one():
    cfg = build_config(text=SMALL_TEXT, vision=SMALL_VISION)
    s = synthetic_sample(cfg, 448, prompt_tokens=300, answer_tokens=150)
    # 448 px, patch 16 -> 28x28 patches per image, merged 2x2 -> 196 tokens
    assert int((s["input_ids"] == cfg.image_token_id).sum()) == 2 * 196
    assert s["pixel_values"].shape == (2 * 28 * 28, 3 * 2 * 16 * 16)
    assert s["input_ids"].shape[1] == 300 + 150 + 2 * (196 + 2)
    assert int((s["labels"] != -100).sum()) == 150 and (s["labels"][0, -150:] == s["input_ids"][0, -150:]).all()
    assert (s["mm_token_type_ids"] == (s["input_ids"] == cfg.image_token_id)).all()
    with pytest.raises(ValueError, match="multiple of"):
        synthetic_sample(cfg, 450, 10, 10)


@pytest.mark.parametrize("checkpointing", [False, True])
def test_bench_gpu_runs_its_code_path_on_cpu(checkpointing):
    r = bench_gpu(device="cpu", dtype="float32", image_size=64, prompt_tokens=40, answer_tokens=12, decision_batch=2,
                  activation_checkpointing=checkpointing, text=SMALL_TEXT, vision=SMALL_VISION)
    assert r["activation_checkpointing"] is checkpointing
    assert r["new_tokens"] == 12 and r["visual_tokens_per_image"] == 4
    assert 0 < r["trainable_parameters"] < r["parameters"]  # LoRA only
    assert r["train_peak_gb"] is None and r["train_step_s"] > 0 and torch.isfinite(torch.tensor(r["loss"]))


def test_bench_gpu_refuses_cuda_without_a_gpu():
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(RuntimeError, match="no GPU"):
        bench_gpu(device="cuda", text=SMALL_TEXT, vision=SMALL_VISION)
