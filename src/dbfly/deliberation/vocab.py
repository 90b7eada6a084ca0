"""Label vocabularies in the paper's order, and their integer codes for batched labelling."""
DIRECTIONS = ("front_left", "front", "front_right", "down")
CORRIDOR_STATES = ("corridor_centered", "corridor_left_deviation", "corridor_right_deviation", "corridor_down_approach")
DIAGNOSES = (
    "forward_progress", "lateral_realign_left", "lateral_realign_right", "vertical_realign",
    "approach_and_contract", "terminal_converging", "fine_realign",
)
ACTIONS = ("forward", "forward_left", "forward_right", "forward_down", "descend", "align_left_down", "align_right_down", "hover")
EXCLUSIONS = ("unassigned", "corridor_incompatible")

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
