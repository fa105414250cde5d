"""Stage `cot`: a chain-of-thought reasoning target for every training sample (paper App.
"Chain-of-Thought Reasoning Targets").

    core       the sample / caption / step types, the vocabularies and the validator (the lowest layer)
    nouns      category nouns (singular phrase, plural)
    templates  the offline STAND-INS: TemplateCaptioner / TemplateComposer and their phrase banks
    remote     the real backends: OpenAI-compatible captioner and composer, the response cache
    pipeline   the stage itself: generate_cot, run_cot_stage, the Prefect flow's shards

Layers import downward only (pipeline -> templates / remote -> core / nouns). This module
re-exports core and pipeline, so `from refineany3d.curation.cot import run_cot_stage` works.
"""

from __future__ import annotations

from .core import *  # noqa: F401,F403
from .core import __all__ as _core_all
from .pipeline import *  # noqa: F401,F403
from .pipeline import __all__ as _pipeline_all

__all__ = sorted(set(_core_all) | set(_pipeline_all))
