"""The transformers backend with a tiny, randomly initialised Qwen2.5-VL built here (no downloads)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from reasoning_helpers import group_scene

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from bt_companion.errors import ConfigError  # noqa: E402
from bt_companion.reasoning.parse import REASONS  # noqa: E402
from bt_companion.reasoning.prompt_examples import group_example_png  # noqa: E402
from bt_companion.reasoning.prompts import load_prompt  # noqa: E402
from bt_companion.reasoning.render import encode_png, render_group_image  # noqa: E402
from bt_companion.reasoning.transformers_backend import IMAGE_TOKEN, TransformersBackend  # noqa: E402
from bt_companion.reasoning.vlm import EXAMPLE_CAPTION, REAL_CAPTION, VlmReasoner, VlmRequest  # noqa: E402

SPECIALS = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>",
            "<|image_pad|>", "<|video_pad|>"]


def _tiny_checkpoint(path: Path) -> Path:
    """A byte-level tokenizer with Qwen's special tokens and a 2-layer Qwen2.5-VL, saved to ``path``."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast, Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

    alphabet = pre_tokenizers.ByteLevel.alphabet()
    vocab = {ch: i for i, ch in enumerate(sorted(alphabet))}
    tok = Tokenizer(models.BPE(vocab=vocab, merges=[]))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>")
    fast.add_special_tokens({"additional_special_tokens": SPECIALS})
    ids: dict[str, int] = {t: int(fast.convert_tokens_to_ids(t)) for t in SPECIALS}  # type: ignore[arg-type]
    fast.save_pretrained(path)

    config = Qwen2_5_VLConfig(
        text_config={
            "vocab_size": len(fast), "hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 2,
            "num_attention_heads": 4, "num_key_value_heads": 2, "max_position_embeddings": 8192,
            "rope_scaling": {"type": "mrope", "mrope_section": [1, 1, 2]},
            "bos_token_id": ids["<|endoftext|>"], "eos_token_id": ids["<|im_end|>"],
            "pad_token_id": ids["<|endoftext|>"],
        },
        vision_config={
            "depth": 2, "hidden_size": 32, "intermediate_size": 64, "num_heads": 4, "out_hidden_size": 32,
            "patch_size": 14, "spatial_merge_size": 2, "temporal_patch_size": 2, "fullatt_block_indexes": [1],
            "window_size": 56,
        },
        image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"],
    )
    torch.manual_seed(0)
    Qwen2_5_VLForConditionalGeneration(config).save_pretrained(path)
    Qwen2VLImageProcessorPil().save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    torch.set_num_threads(2)
    return _tiny_checkpoint(tmp_path_factory.mktemp("tiny_qwen"))


@pytest.fixture(scope="module")
def backend(checkpoint) -> TransformersBackend:
    return TransformersBackend(model_path=str(checkpoint), device="auto", max_new_tokens=12,
                               max_pixels=28 * 28 * 64)


@pytest.mark.slow
def test_loads_on_gpu_when_present(backend):
    assert backend.device == ("cuda" if torch.cuda.is_available() else "cpu")
    assert next(backend.model.parameters()).device.type == backend.device.split(":")[0]


def test_encode_matches_the_image_grid(backend):
    png = encode_png(render_group_image(group_scene(), size_px=256))
    inputs = backend.encode(VlmRequest("sys", "user text", png, "s", {}))
    grid = inputs["image_grid_thw"][0]
    n_pad = int((inputs["input_ids"][0] == backend.tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)).sum())
    assert n_pad == int(grid.prod()) // 4  # one token per 2x2 merged patch, as Qwen's processor does
    assert inputs["pixel_values"].shape[0] == int(grid.prod())


@pytest.mark.slow
def test_one_real_generate_through_the_reasoner(backend):
    reasoner = VlmReasoner(backend, image_px=256)
    answer = reasoner.identify_group(group_scene(), previous=None)
    # A random model writes random bytes: the answer must be rejected with a named reason, never used.
    assert answer.prompt_version == load_prompt("identify_group").version_tag
    assert answer.latency_s > 0.0 and answer.backend.startswith("transformers")
    assert not answer.ok and answer.group is None
    assert answer.error.split(":")[0] in REASONS
    assert reasoner.rejections.rejected == 1


def test_encode_two_images_example_first(backend):
    """Example and real picture: one pad-token run per image, in order, each after its caption."""
    real = encode_png(render_group_image(group_scene(), size_px=256))
    example = group_example_png(256, 4.0)
    inputs = backend.encode(VlmRequest("sys", "user text", real, "s", {}, example_png=example))
    grid = inputs["image_grid_thw"]
    assert grid.shape[0] == 2
    pad = backend.tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)
    ids = inputs["input_ids"][0].tolist()
    runs, k = [], 0
    while k < len(ids):  # lengths of the runs of consecutive pad tokens
        if ids[k] == pad:
            j = k
            while j < len(ids) and ids[j] == pad:
                j += 1
            runs.append(j - k)
            k = j
        else:
            k += 1
    assert runs == [int(g.prod()) // 4 for g in grid]
    assert inputs["pixel_values"].shape[0] == int(grid.prod(dim=1).sum())
    text = backend.tokenizer.decode(inputs["input_ids"][0])
    assert text.index(EXAMPLE_CAPTION) < text.index(REAL_CAPTION) < text.index("user text")


def test_decoding_a_valid_answer(backend, monkeypatch):
    """The success path: generated ids are decoded past the prompt and parsed."""
    reply = json.dumps({"reasoning": "1 and 2 walk with R", "members": [1, 2]})

    def fake_generate(input_ids, **kwargs):
        new = backend.tokenizer(reply, return_tensors="pt", add_special_tokens=False)["input_ids"]
        return torch.cat([input_ids, new.to(input_ids.device)], dim=1)

    monkeypatch.setattr(backend.model, "generate", fake_generate)
    answer = VlmReasoner(backend, image_px=256).identify_group(group_scene(), previous=None)
    assert answer.ok, answer.error
    assert answer.group.members == frozenset({1, 2})


def test_not_a_model_directory(tmp_path):
    with pytest.raises(ConfigError, match=r"no config\.json"):
        TransformersBackend(model_path=str(tmp_path))
