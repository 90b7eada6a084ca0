"""The DBFly LightningModule: an HF vision-language model (+ LoRA) trained on a variant's
serialised answers with the prompt masked out of the loss (paper eq. 13)."""
from __future__ import annotations

import math
from typing import Any

import lightning as L
import numpy as np
import torch

from ..prompting import parse_answer
from ..variants import Variant
from .encoding import model_inputs

LORA_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")


class NonFiniteLossError(RuntimeError):
    pass


def vision_frozen(finetune: str, freeze_vision: "bool | None") -> bool:
    """Whether fine-tuning leaves the vision tower (patch stem, blocks, mergers) as the base has it.
    None: the mode's own answer (LoRA: frozen, as the paper's; full: trained). LoRA adapts only the
    language model's projections, so asking it to train the tower is an error, not a silent no-op."""
    if finetune not in ("lora", "full"):
        raise ValueError(f"finetune must be 'lora' or 'full', got {finetune!r}")
    if freeze_vision is None:
        return finetune == "lora"
    if not isinstance(freeze_vision, bool):
        raise ValueError(f"model.freeze_vision must be true, false or null, got {freeze_vision!r}")
    if finetune == "lora" and not freeze_vision:
        raise ValueError("model.freeze_vision=false with finetune=lora: LoRA adapts only the language model's "
                         "projections, the vision tower stays frozen (model.finetune=full trains it)")
    return freeze_vision


def apply_finetuning(model, finetune: str, lora: dict | None = None, freeze_vision: "bool | None" = None):
    """LoRA on the language model's projections only, vision tower frozen; or full fine-tuning,
    of everything or (`freeze_vision`) of everything but the vision tower."""
    frozen = vision_frozen(finetune, freeze_vision)
    if finetune == "full":
        for p in model.parameters():
            p.requires_grad_(True)
        if frozen:  # no gradient reaches the tower: its backward (~a third of a tiny model's step) is skipped
            model.model.visual.requires_grad_(False)
        return model
    from peft import LoraConfig, get_peft_model

    lora = dict(lora or {})
    targets = tuple(lora.pop("target_modules", LORA_TARGETS))
    # a regex so that only the language model's projections are adapted (never the vision tower)
    pattern = r".*language_model.*\.(" + "|".join(targets) + r")$"
    cfg = LoraConfig(r=int(lora.get("r", 8)), lora_alpha=int(lora.get("alpha", 16)),
                     lora_dropout=float(lora.get("dropout", 0.0)), target_modules=pattern, bias="none")
    return get_peft_model(model, cfg)


def answer_window(labels: torch.Tensor) -> int:
    """Number of final positions whose logits the loss needs: every supervised token and the
    position before the first one (its predictor)."""
    supervised = (labels[:, 1:] != -100).any(0).nonzero()
    if len(supervised) == 0:
        raise ValueError("a batch without supervised tokens (every label is -100)")
    return int(labels.shape[1] - supervised[0, 0])


def answer_loss(model, batch: dict, decision_weight: float = 1.0, parts: dict | None = None) -> torch.Tensor:
    """Eq. 13 over the supervised tokens, with the LM head applied only to the answer window
    (the prompt's ~80% of positions carry no loss, so their logits are never computed).

    `decision_weight` != 1 weighs the tokens of the answer's decision part (the fields before
    the waypoints, ``batch["decision_mask"]``) that much against the waypoint and end tokens:
    sum(w * nll) / sum(w). 1 is the paper's plain mean. `parts`: filled with the detached
    mean token loss of each part ("decision", "waypoints"), for logging."""
    labels = batch["labels"]
    k = answer_window(labels)
    logits = model(**model_inputs(batch), logits_to_keep=k).logits
    # logits at window position j predict the token at j+1 (teacher forcing)
    flat_logits, target = logits[:, :-1].flatten(0, 1).float(), labels[:, labels.shape[1] - k + 1:].flatten()
    if decision_weight == 1.0 and parts is None:
        return torch.nn.functional.cross_entropy(flat_logits, target, ignore_index=-100)  # the plain mean
    if "decision_mask" not in batch:
        raise ValueError("a decision weight or part losses need the batch's decision_mask (encode_example, train=True)")
    nll = torch.nn.functional.cross_entropy(flat_logits, target, ignore_index=-100, reduction="none")
    sup = target != -100
    dec = batch["decision_mask"][:, labels.shape[1] - k + 1:].flatten().bool() & sup
    if parts is not None:
        for name, m in (("decision", dec), ("waypoints", sup & ~dec)):
            parts[name] = nll.detach()[m].mean() if m.any() else torch.tensor(float("nan"))
    w = torch.where(dec, float(decision_weight), 1.0) * sup
    return (nll * w).sum() / w.sum()


def warmup_cosine(step: int, total: int, warmup: int) -> float:
    """LR multiplier: linear warmup then cosine decay to 0 (LLaMA-Factory's default schedule)."""
    if step < warmup:
        return (step + 1) / max(1, warmup)
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


class DBFlyModule(L.LightningModule):
    def __init__(self, model, processor, variant: Variant, lr: float = 1e-4, weight_decay: float = 0.0,
                 warmup_ratio: float = 0.1, betas: tuple[float, float] = (0.9, 0.999),
                 activation_checkpointing: bool = False, decision_weight: float = 1.0,
                 grounding: dict | None = None, visual_tokens: int = 0):
        super().__init__()
        if not decision_weight > 0:
            raise ValueError(f"decision_weight must be > 0 (1 = the paper's plain loss), got {decision_weight}")
        self.decision_weight = float(decision_weight)
        self.model, self.processor, self.variant = model, processor, variant
        self.lr, self.weight_decay, self.warmup_ratio, self.betas = float(lr), float(weight_decay), float(warmup_ratio), betas
        if activation_checkpointing:
            self.model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
        self.save_hyperparameters(ignore=["model", "processor", "variant"])
        # auxiliary grounding terms beside eq. 13 (train.grounding; off unless a weight is > 0)
        g = dict(grounding or {})
        self.grounding = None
        if g.get("dense_weight", 0) > 0 or g.get("target_weight", 0) > 0:
            from .finetune_grounding import FinetuneGrounding

            self.grounding = FinetuneGrounding(model, g.get("dense_weight", 0.0), g.get("target_weight", 0.0),
                                               visual_tokens)

    def drop_grounding(self) -> None:
        """Remove the grounding heads and hooks (after training: the exported model is plain)."""
        if self.grounding is not None:
            self.grounding.remove()
            self.grounding = None

    # ------------------------------------------------------------------ training
    def on_fit_start(self) -> None:
        self.model.train()  # from_pretrained returns eval mode; dropout etc. must be on for training

    def on_train_epoch_start(self) -> None:
        self.model.train()  # validation switched it to eval

    def forward(self, **batch):
        return self.model(**model_inputs(batch))

    def training_step(self, batch, batch_idx):
        parts: dict = {}
        loss = answer_loss(self.model, batch, self.decision_weight, parts)
        if self.grounding is not None:
            aux, aux_parts = self.grounding.loss(batch)
            loss = loss + aux
            parts.update({k: v.detach() for k, v in aux_parts.items()})
        if not torch.isfinite(loss):
            raise NonFiniteLossError(f"loss is {loss.item()} at global step {self.global_step} (batch {batch_idx}); "
                                     "training stopped")
        n_tok = int((batch["labels"] != -100).sum())
        bs = batch["input_ids"].shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=bs)
        for name, v in parts.items():  # the token loss of each answer part, whatever the weight
            self.log(f"train/loss_{name}", v, batch_size=bs)
        self.log("train/supervised_tokens", float(n_tok), reduce_fx="sum", batch_size=batch["input_ids"].shape[0])
        return loss

    def answer_loss(self, batch) -> torch.Tensor:
        return answer_loss(self.model, batch, self.decision_weight)

    def validation_step(self, batch, batch_idx):
        out = self.model(**model_inputs(batch), labels=batch["labels"])  # val/loss: the plain eq. 13 mean
        bs = batch["input_ids"].shape[0]
        self.log("val/loss", out.loss, prog_bar=True, batch_size=bs, sync_dist=True)
        for k, v in self.field_scores(out.logits, batch["labels"]).items():
            self.log(f"val/{k}", v, batch_size=bs, sync_dist=True)

    def field_scores(self, logits: torch.Tensor, labels: torch.Tensor) -> dict[str, float]:
        """Teacher-forced per-field accuracy and waypoint L2: argmax tokens at the supervised
        positions decoded and parsed with the same parser as the policy. Each field is
        predicted after the gold earlier fields, so a late field is easier than in free
        running: `stop` after a gold "hover" is nearly given (acc_stop ~1 early in training)."""
        tok = self.processor.tokenizer
        pred = logits[:, :-1].argmax(-1)
        gold = labels[:, 1:]
        scores: dict[str, list] = {}
        for p_row, g_row in zip(pred, gold):
            m = g_row != -100
            p_text = tok.decode(p_row[m].tolist(), skip_special_tokens=True)
            g_text = tok.decode(g_row[m].tolist(), skip_special_tokens=True)
            p, g = parse_answer(p_text, self.variant), parse_answer(g_text, self.variant)
            for f in self.variant.fields:
                scores.setdefault(f"acc_{f}", []).append(float(getattr(p, f) == getattr(g, f)))
            scores.setdefault("waypoint_l2", []).append(float(np.linalg.norm(p.waypoints_body - g.waypoints_body, axis=1).mean()))
            scores.setdefault("parse_ok", []).append(float(p.parse_ok))
        return {k: float(np.mean(v)) for k, v in scores.items()}

    # ---------------------------------------------------------------- optimizer
    def configure_optimizers(self):
        params = [p for p in self.model.parameters() if p.requires_grad]
        if self.grounding is not None:
            params += list(self.grounding.parameters())
        if not params:
            raise ValueError("no trainable parameters (check finetune / LoRA targets)")
        opt = torch.optim.AdamW(params, lr=self.lr, weight_decay=self.weight_decay, betas=tuple(self.betas))
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warmup = int(math.ceil(self.warmup_ratio * total))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: warmup_cosine(s, total, warmup))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # ------------------------------------------------------------- checkpoints
    def trainable_names(self) -> set[str]:
        return {f"model.{n}" for n, p in self.model.named_parameters() if p.requires_grad}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Keep only the trainable weights (the adapter) next to the optimizer state."""
        keep = self.trainable_names()
        checkpoint["state_dict"] = {k: v for k, v in checkpoint["state_dict"].items() if k in keep}
        checkpoint["dbfly_trainable_only"] = True

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Fill the frozen weights from the base model so the strict load succeeds."""
        if checkpoint.get("dbfly_trainable_only"):
            full = self.state_dict()
            full.update(checkpoint["state_dict"])
            checkpoint["state_dict"] = full
