"""The GPU check's code path, run on CPU with a scaled-down configuration (the real one needs a GPU)."""
import pytest
import torch

from dbfly.bench.gpu_bench import CPU_SCALE, QWEN3VL_8B, bench_gpu, build_config, build_model, synthetic_sample

SMALL_TEXT, SMALL_VISION = CPU_SCALE["text"], CPU_SCALE["vision"]


def test_the_8b_configuration_has_the_published_size():
    from transformers import Qwen3VLForConditionalGeneration

    with torch.device("meta"):
        model = Qwen3VLForConditionalGeneration(build_config(QWEN3VL_8B))
    n = sum(p.numel() for p in model.parameters())
    assert 8.7e9 < n < 8.85e9, n  # Qwen3-VL-8B: 8.77B parameters


def test_the_model_is_built_in_its_dtype_without_a_float32_copy():
    """Every tensor the build creates is recorded: in bf16 no float32 tensor bigger than a rotary
    table appears (a build in fp32 then .to(bf16) makes the 151936 x 64 embedding in fp32 first)."""
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils._pytree import tree_leaves

    class LargestFloat32(TorchDispatchMode):
        largest = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            for t in tree_leaves(out):
                if isinstance(t, torch.Tensor) and t.dtype == torch.float32:
                    self.largest = max(self.largest, t.numel())
            return out

    cfg = build_config(text=SMALL_TEXT, vision=SMALL_VISION)
    with LargestFloat32() as seen:
        model = build_model(cfg, "cpu", torch.bfloat16)
    assert {p.dtype for p in model.parameters()} == {torch.bfloat16}
    assert seen.largest < 10_000, seen.largest  # 151936 * 64 = 9.7M elements for an fp32 embedding
    assert torch.get_default_dtype() == torch.float32  # restored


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
    assert r["train_step_s"] > 0 and torch.isfinite(torch.tensor(r["loss"]))
    # memory is a GPU reading: allocated and reserved peaks, and fits_40gb, are None on CPU
    for k in ("build", "train", "decision"):
        assert r[f"{k}_peak_allocated_gb"] is None and r[f"{k}_peak_reserved_gb"] is None
    assert r["fits_40gb"] is None and r["parameter_dtypes"] == ["torch.float32"]


def test_bench_gpu_refuses_cuda_without_a_gpu():
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(RuntimeError, match="no GPU"):
        bench_gpu(device="cuda", text=SMALL_TEXT, vision=SMALL_VISION)
