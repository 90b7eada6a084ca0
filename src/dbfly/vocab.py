"""The shared words of dbfly, in one leaf module (it imports nothing from the package).

The paper's label vocabularies in its order (appendix A.3 prompt boxes) with their integer
codes for batched labelling, the answer's waypoint count, the benchmark's splits, the closed
loop's end reasons, and the words the procedural world writes into instructions (colours,
object categories, landmark phrases)."""
from __future__ import annotations

# ------------------------------------------------------------------ deliberation labels
DIRECTIONS = ("front_left", "front", "front_right", "down")
CORRIDOR_STATES = ("corridor_centered", "corridor_left_deviation", "corridor_right_deviation", "corridor_down_approach")
DIAGNOSES = (
    "forward_progress", "lateral_realign_left", "lateral_realign_right", "vertical_realign",
    "approach_and_contract", "terminal_converging", "fine_realign",
)
ACTIONS = ("forward", "forward_left", "forward_right", "forward_down", "descend", "align_left_down", "align_right_down", "hover")
EXCLUSIONS = ("unassigned", "corridor_incompatible")
STOP_VALUES = ("yes", "no")  # the answer's stop field
N_WAYPOINTS = 5  # body-frame waypoints per answer

# allowed values of each enum field of the answer (stop is a bool, handled apart)
FIELD_VALUES: dict[str, tuple[str, ...]] = {"target_direction": DIRECTIONS, "diagnosis": DIAGNOSES, "action": ACTIONS}

NONE = -1  # no label (excluded or not applicable)
D_FL, D_F, D_FR, D_DOWN = range(4)
C_CENTERED, C_LEFT, C_RIGHT, C_DOWN = range(4)
Z_FWD, Z_LAT_L, Z_LAT_R, Z_VERT, Z_APPROACH, Z_TERMINAL, Z_FINE = range(7)
A_FWD, A_FWD_L, A_FWD_R, A_FWD_DOWN, A_DESCEND, A_ALIGN_L, A_ALIGN_R, A_HOVER = range(8)
X_NONE, X_UNASSIGNED, X_CORRIDOR = 0, 1, 2

DIRECTION_CODE = {n: i for i, n in enumerate(DIRECTIONS)}
CORRIDOR_CODE = {n: i for i, n in enumerate(CORRIDOR_STATES)}
DIAGNOSIS_CODE = {n: i for i, n in enumerate(DIAGNOSES)}
ACTION_CODE = {n: i for i, n in enumerate(ACTIONS)}


def decode(codes, names):
    """Integer codes to names (None for NONE)."""
    return [names[c] if c >= 0 else None for c in codes]


# ------------------------------------------------------------------ benchmark splits
SPLITS = ("train", "test", "unobject", "unscene")
EVAL_SPLITS = ("test", "unobject", "unscene")  # what `all` means wherever a split is chosen
SPLIT_NAMES = {"test": "Test", "unobject": "Test UO", "unscene": "Test US", "train": "Train", "overall": "Overall"}


def resolve_splits(split: str) -> list[str]:
    """`all` (the three evaluation splits) or a comma list."""
    if str(split) == "all":
        return list(EVAL_SPLITS)
    return [s.strip() for s in str(split).split(",") if s.strip()]


# ------------------------------------------------------------------ closed loop
END_REASONS = ("stop", "collision", "no_progress", "step_limit", "sim_error")

# ------------------------------------------------------------------ the world's instruction words
COLOUR_NAMES = ("white", "red", "blue", "green", "yellow", "black", "orange", "grey", "brown", "purple", "pink")
CATEGORY_NAMES = ("car", "truck", "bus", "van", "motorcycle", "bicycle", "person", "dog", "horse", "cow", "table",
                  "umbrella table", "bench", "tent", "boat", "container", "forklift", "tractor")
# landmark phrases by the nearest obstacle's category and by the ground's material
NEAR_PHRASES = {"building": "near the building", "warehouse": "near the warehouse", "container": "beside the containers",
                "tree": "near the trees", "kiosk": "near the kiosk", "tank": "near the tanks", "shed": "near the shed"}
MATERIAL_PHRASES = {"grass": "on the grass", "road": "on the road", "pavement": "on the pavement", "water": "on the water",
                    "concrete": "in the yard", "dirt": "on the path", "sand": "on the sand", "marking": "on the road"}
POND, WATERSIDE, CITY_STREET, QUAY = "by the pond", "by the water", "on the city street", "on the quay"
# every phrase the world generates, each once
LANDMARK_PHRASES = tuple(dict.fromkeys([*NEAR_PHRASES.values(), *MATERIAL_PHRASES.values(),
                                        POND, WATERSIDE, CITY_STREET, QUAY]))
