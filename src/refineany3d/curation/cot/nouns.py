"""Category nouns for the CoT text: singular phrase and plural of every category whose name is not
a plain countable singular noun (read by the validator's identify check and the template stand-in)."""

from __future__ import annotations

# ---------------------------------------------------------------------------------------------
# Nouns: singular phrase (grammatically singular, no article) and plural, for every category
# whose name is not a plain countable singular noun.
# ---------------------------------------------------------------------------------------------
NOUNS: dict[str, tuple[str, str]] = {
    "books": ("stack of books", "stacks of books"),
    "shelves": ("set of shelves", "shelving units"),
    "blinds": ("set of blinds", "window blinds"),
    "shoes": ("pair of shoes", "pairs of shoes"),
    "clothes": ("pile of clothes", "piles of clothes"),
    "plates": ("stack of plates", "stacks of plates"),
    "tissues": ("box of tissues", "tissue boxes"),
    "drawers": ("chest of drawers", "chests of drawers"),
    "toys": ("toy", "toys"),
    "utensils": ("set of utensils", "utensil sets"),
    "stationery": ("stationery item", "stationery items"),
    "electronics": ("electronic device", "electronic devices"),
    "person": ("person", "people"),
    "mouse": ("mouse", "mice"),
    "soundsystem": ("sound system", "sound systems"),
    "toilet paper": ("roll of toilet paper", "toilet paper rolls"),
    "fire place": ("fireplace", "fireplaces"),
    "misc": ("object", "objects"),
    "dontcare": ("object", "objects"),
    "machine": ("machine", "machines"),
}


def plural_of(noun: str) -> str:
    if noun.endswith(("s", "x", "ch", "sh")):
        return noun + "es"
    if noun.endswith("y") and noun[-2:-1] not in "aeiou":
        return noun[:-1] + "ies"
    return noun + "s"


def noun_forms(category: str) -> tuple[str, str]:
    """(singular phrase, plural) of a category, e.g. ('pair of shoes', 'pairs of shoes')."""
    if category in NOUNS:
        return NOUNS[category]
    return category, plural_of(category)


__all__ = ["NOUNS", "noun_forms", "plural_of"]
