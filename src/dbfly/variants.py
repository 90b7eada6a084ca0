"""The Variant record: the only thing that differs between the paper's rows (DESIGN.md)."""
from __future__ import annotations

from dataclasses import dataclass, replace

FIELDS = ("target_direction", "diagnosis", "action", "stop")
STOP_LABELS = ("convergence", "proximity")
STOP_POLICIES = ("model", "threshold", "detector")


@dataclass(frozen=True)
class Variant:
    name: str
    fields: tuple[str, ...] = FIELDS  # deliberation fields in the answer; waypoints always
    corridor: bool = True  # corridor state in the prompt and in diagnosis construction
    stop_label: str | None = "convergence"  # eq. 9-11, or b_prox alone
    stop_policy: str = "model"
    sampling: bool = True

    def __post_init__(self):
        bad = [f for f in self.fields if f not in FIELDS]
        if bad:
            raise ValueError(f"variant {self.name!r}: unknown fields {bad}; allowed {FIELDS}")
        object.__setattr__(self, "fields", tuple(f for f in FIELDS if f in self.fields))
        if self.stop_label is not None and self.stop_label not in STOP_LABELS:
            raise ValueError(f"variant {self.name!r}: stop_label {self.stop_label!r} not in {STOP_LABELS}")
        if self.stop_policy not in STOP_POLICIES:
            raise ValueError(f"variant {self.name!r}: stop_policy {self.stop_policy!r} not in {STOP_POLICIES}")
        if self.stop_policy == "model" and "stop" not in self.fields:
            raise ValueError(f"variant {self.name!r}: stop_policy=model needs the 'stop' field")

    def has(self, field_name: str) -> bool:
        return field_name in self.fields

    def with_(self, **kw) -> "Variant":
        return replace(self, **kw)


D, Z, A, S = FIELDS
VARIANTS: dict[str, Variant] = {
    "full": Variant("full"),
    "wo_vgsd": Variant("wo_vgsd", fields=(), corridor=True, stop_label=None, stop_policy="threshold"),
    "wo_smdc": Variant("wo_smdc", fields=(S,)),
    "wo_corr": Variant("wo_corr", corridor=False),
    "wo_stop": Variant("wo_stop", stop_label="proximity"),
    "wo_s": Variant("wo_s", sampling=False),
    "wo_cv": Variant("wo_cv", fields=(), corridor=False, stop_label=None, stop_policy="threshold"),
    "wo_cvs": Variant("wo_cvs", fields=(), corridor=False, stop_label=None, stop_policy="threshold", sampling=False),
    # direct-mapping baselines, re-implemented in the style of those methods (issue 4)
    "traveluav_style": Variant("traveluav_style", fields=(), corridor=False, stop_label=None, stop_policy="detector", sampling=False),
    "dg3vln_style": Variant("dg3vln_style", fields=(D,), corridor=False, stop_label=None, stop_policy="detector", sampling=False),
}
PAPER_VARIANTS = ("full", "wo_vgsd", "wo_smdc", "wo_corr", "wo_stop", "wo_s", "wo_cv", "wo_cvs")


def get_variant(name: "str | Variant | None") -> Variant:
    if name is None:
        return VARIANTS["full"]
    if isinstance(name, Variant):
        return name
    try:
        return VARIANTS[name]
    except KeyError:
        raise ValueError(f"unknown variant {name!r}; known: {sorted(VARIANTS)}") from None


def variant_from_config(cfg) -> Variant:
    """A Variant from a `variant=` config group node (conf/variant/*.yaml)."""
    d = dict(cfg)
    d["fields"] = tuple(d.get("fields") or ())
    return Variant(**d)
