"""Omni3D's global category id table (stats.json, 98 ids) and the evaluation class sets.

Names outside the table (e.g. KITTI's Misc) get a project extension id >= 1000, so that an
Omni3D tool still sees a unique integer; the extension is listed in EXTENSION_IDS.
"""

from __future__ import annotations

OMNI3D_NAMES = (
    "pedestrian car dontcare cyclist van truck tram person|traffic cone|barrier|motorcycle|bicycle|bus|"
    "trailer|books|bottle|camera|cereal box|chair|cup|laptop|shoes|towel|blinds|window|lamp|shelves|"
    "mirror|sink|cabinet|bathtub|door|toilet|desk|box|bookcase|picture|table|counter|bed|night stand|"
    "dresser|pillow|sofa|television|floor mat|curtain|clothes|stationery|refrigerator|board|kitchen pan|"
    "bin|stove|microwave|plates|bowl|oven|vase|faucet|tissues|machine|printer|monitor|podium|cart|"
    "projector|electronics|computer|air conditioner|drawers|coffee maker|toaster|potted plant|painting|"
    "bag|tray|keyboard|blanket|rack|phone|mouse|fire extinguisher|toys|ladder|fan|glass|clock|"
    "toilet paper|closet|fume hood|utensils|soundsystem|fire place|shower curtain|remote|pen|fireplace"
)


def _split_names(spec: str) -> tuple[str, ...]:
    head, *rest = spec.split("|")
    return tuple(head.split(" ")) + tuple(rest)


CATEGORY_NAMES: tuple[str, ...] = _split_names(OMNI3D_NAMES)
assert len(CATEGORY_NAMES) == 98, len(CATEGORY_NAMES)
NAME_TO_ID: dict[str, int] = {n: i for i, n in enumerate(CATEGORY_NAMES)}

EXTENSION_IDS: dict[str, int] = {"misc": 1000}

IGNORE_NAMES = ("dontcare", "ignore", "void")

OMNI3D_50 = (
    "chair table cabinet car lamp books sofa pedestrian picture window pillow truck door blinds sink "
    "shelves television shoes cup bottle bookcase laptop desk|cereal box|floor mat|traffic cone|mirror|"
    "barrier|counter|camera|bicycle|toilet|bus|bed|refrigerator|trailer|box|oven|clothes|van|towel|"
    "motorcycle|night stand|stove|machine|stationery|bathtub|cyclist|curtain|bin"
)
OMNI3D_50_NAMES: tuple[str, ...] = _split_names(OMNI3D_50)
assert len(OMNI3D_50_NAMES) == 50, len(OMNI3D_50_NAMES)

OMNI3D_OUT = (
    "cyclist",
    "pedestrian",
    "trailer",
    "bus",
    "motorcycle",
    "car",
    "barrier",
    "truck",
    "van",
    "traffic cone",
    "bicycle",
)


def category_id(name: str) -> int:
    """Global Omni3D id of a category name, or its extension id; KeyError for an unknown name."""
    if name in NAME_TO_ID:
        return NAME_TO_ID[name]
    if name in EXTENSION_IDS:
        return EXTENSION_IDS[name]
    raise KeyError(f"category {name!r} is neither in Omni3D's id table nor in EXTENSION_IDS")


def categories_json(names: list[str] | tuple[str, ...]) -> list[dict]:
    """The `categories` list of a dataset JSON for these names, sorted by id."""
    rows = [{"id": category_id(n), "name": n, "supercategory": supercategory(n)} for n in set(names)]
    return sorted(rows, key=lambda r: r["id"])


def supercategory(name: str) -> str:
    if name in ("pedestrian", "person", "cyclist"):
        return "person"
    if name in OMNI3D_OUT or name in ("tram",):
        return "vehicle & road"
    return "nan"
