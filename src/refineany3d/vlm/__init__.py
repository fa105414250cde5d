"""The RefineAny3D VLM (paper §3, App. "Implementation Details", "Two-Stage Training Protocol",
"Decoding") on transformers' Qwen3-VL.

    builder   load a Qwen3-VL checkpoint folder, or build a tiny random one (config + locally
              trained Qwen2-style tokenizer + processor + chat template) saved as an HF folder
    tokens    the action tokens as single special tokens, semantic / random / anchor init,
              the factored (6 tokens), joint (7 tokens) and plain-text schemes
    prompt    the fixed instruction, the chat messages, image sizing (no silent resize)
    data      samples.parquet + cot.parquet -> rendered image + prompt -> masked labels; collation
    train     Stage 1 (only the new token rows) and Stage 2 (LLM + rows, vision frozen), accelerate
    decode    greedy decoding with the action grammar enforced by a LogitsProcessor
    backend   the `vlm` (local transformers) and `vllm` (OpenAI-compatible server) decide backends
    serve     a small OpenAI-compatible chat-completions server over a local checkpoint (CPU/tests)
    export    the servable HF folder + the JSON action-token contract
    evaluate  DirAcc / FullAcc and ms/object, with and without the CoT
    runtime   a trained folder loaded for decoding (model, processor, scheme, ids, sizing)
    pipeline  the DVC stages train_stage1 / train_stage2 / export_vlm as library functions
    corpus    the tokenizer corpus of the tiny model, generated locally
    runinfo   run.json: resolved params, token ids, prompt, git SHA
    fixtures  small samples / cot / crops in the contract's format (tests and benchmarks only)

On a CPU machine everything runs with the tiny random-init model; its numbers are labelled
TINY_MODEL_LABEL everywhere and are not the paper's model.
"""

TINY_MODEL_LABEL = "tiny random-init Qwen3-VL trained on CPU — not the paper's model"
