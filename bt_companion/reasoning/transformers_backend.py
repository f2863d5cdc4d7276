"""VLM backend for a local Qwen2.5-VL checkpoint, run with transformers (on a GPU when present).

The paper's on-board model is Qwen2.5-VL-7B. This loads it from a local directory only
(``local_files_only``: nothing is downloaded at run time) with
``Qwen2_5_VLForConditionalGeneration``. transformers' ``AutoProcessor`` for Qwen needs
torchvision, which does not import beside this torch, so the two halves of the processor
are driven directly: the PIL image processor (``Qwen2VLImageProcessorPil``) turns the
picture into patches and a (t, h, w) grid, and the prompt is written in Qwen's chat format
with ``<|image_pad|>`` repeated once per merged patch, exactly what the processor would do.
There is no constrained decoding here; the prompt states the JSON format and the parser is
strict.
"""

from __future__ import annotations

import io
import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from bt_companion.errors import ConfigError
from bt_companion.reasoning.backends import REQUIRED
from bt_companion.reasoning.vlm import TransportError, VlmOptions, VlmReasonerBackend, VlmRequest
from bt_companion.settings import setting

log = logging.getLogger(__name__)

IMAGE_TOKEN = "<|image_pad|>"
VISION_START = "<|vision_start|>"
VISION_END = "<|vision_end|>"


def qwen_chat_prompt(system: str, user: str, n_image_tokens: int | list[int],
                     captions: list[str] | None = None) -> str:
    """Qwen2.5-VL's chat format with the images before the user's text, ready to generate.

    ``n_image_tokens``: the pad-token count of each image (an int: one image), in the order of
    the processor's ``pixel_values``; ``captions``: the text written before each image.
    """
    counts = [n_image_tokens] if isinstance(n_image_tokens, int) else list(n_image_tokens)
    caps = captions if captions is not None else [""] * len(counts)
    if len(caps) != len(counts):
        raise ValueError(f"{len(caps)} captions for {len(counts)} images")
    images = "".join(
        (f"{cap}\n" if cap else "") + VISION_START + IMAGE_TOKEN * n + VISION_END + ("\n" if cap else "")
        for cap, n in zip(caps, counts, strict=True)
    )
    return (
        f"<|im_start|>system\n{system}<|im_end|>\n"
        f"<|im_start|>user\n{images}{user}<|im_end|>\n"
        "<|im_start|>assistant\n"
    )


@dataclass(frozen=True)
class TransformersOptions(VlmOptions):
    """A profile's options for ``backend: transformers``."""

    model_path: str = setting(REQUIRED, "a local directory with the Qwen2.5-VL checkpoint; nothing is downloaded")
    device: str = setting("auto", "torch device (cuda, cuda:1, cpu); auto: CUDA when present")
    dtype: str = setting("auto", "torch dtype (bfloat16, float16, float32); auto: bfloat16 on CUDA, else float32")
    max_new_tokens: int = setting(512, "longest answer (tokens)", minimum=1)
    max_pixels: int = setting(28 * 28 * 1024, "largest image in the vision encoder (pixels)", minimum=1)
    min_pixels: int = setting(56 * 56, "smallest image in the vision encoder (pixels)", minimum=1)


class TransformersReasonerBackend(VlmReasonerBackend):
    """A local Qwen2.5-VL checkpoint run with transformers (on a GPU when present)."""

    Options: ClassVar[type] = TransformersOptions

    def default_deadline_s(self, options: Any) -> float:
        return 6.0

    def client(self, options: Any) -> TransformersBackend:
        return TransformersBackend(**self.client_options(options))


class TransformersBackend:
    """Greedy generation with a local Qwen2.5-VL; ``device`` ``auto`` picks CUDA when present.

    ``max_pixels`` bounds the image's size in the vision encoder (Qwen's own knob; the
    default, 28*28*1024, keeps a 768 px picture near full resolution). ``dtype`` ``auto``
    is bfloat16 on CUDA and float32 on the CPU.
    """

    def __init__(
        self,
        *,
        model_path: str,
        device: str = "auto",
        dtype: str = "auto",
        max_new_tokens: int = 512,
        max_pixels: int = 28 * 28 * 1024,
        min_pixels: int = 56 * 56,
    ) -> None:
        import torch
        from transformers import AutoTokenizer, Qwen2_5_VLForConditionalGeneration
        from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

        path = Path(model_path).expanduser()
        if not (path / "config.json").is_file():
            raise ConfigError(f"transformers backend: {path} is not a model directory (no config.json)")
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if dtype == "auto":
            torch_dtype = torch.bfloat16 if device.startswith("cuda") else torch.float32
        else:
            try:
                torch_dtype = getattr(torch, dtype)
            except AttributeError:
                raise ConfigError(f"transformers backend: unknown dtype {dtype!r}") from None
        self.name = f"transformers:{path.name}"
        self.device = device
        self.max_new_tokens = max_new_tokens
        self._torch = torch
        self.tokenizer = AutoTokenizer.from_pretrained(str(path), local_files_only=True)
        image_kwargs: dict[str, Any] = {"min_pixels": min_pixels, "max_pixels": max_pixels}
        try:
            self.image_processor = Qwen2VLImageProcessorPil.from_pretrained(
                str(path), local_files_only=True, **image_kwargs
            )
        except OSError:
            # A checkpoint saved without preprocessor_config.json: Qwen's defaults are the right ones.
            self.image_processor = Qwen2VLImageProcessorPil(**image_kwargs)
        model: Any = Qwen2_5_VLForConditionalGeneration.from_pretrained(
            str(path), local_files_only=True, dtype=torch_dtype
        )
        self.model = model.to(device)
        self.model.eval()
        for token in (IMAGE_TOKEN, VISION_START, VISION_END, "<|im_start|>", "<|im_end|>"):
            if self.tokenizer.convert_tokens_to_ids(token) in (None, self.tokenizer.unk_token_id):
                raise ConfigError(f"transformers backend: the tokenizer in {path} lacks Qwen's token {token}")
        image_token_id = self.tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)
        if image_token_id != self.model.config.image_token_id:
            raise ConfigError(
                f"transformers backend: tokenizer's {IMAGE_TOKEN} is {image_token_id}, "
                f"the model expects {self.model.config.image_token_id}"
            )
        self._merge = int(getattr(self.image_processor, "merge_size", 2))
        # The group and cell questions arrive on two worker threads; one model generates one
        # answer at a time (on a GPU two would only share it, and double the memory).
        self._lock = threading.Lock()
        self._eos = [self.tokenizer.convert_tokens_to_ids("<|im_end|>")]
        if self.tokenizer.eos_token_id is not None:
            self._eos.append(self.tokenizer.eos_token_id)
        log.info("transformers backend: %s on %s (%s)", path, device, torch_dtype)

    def encode(self, request: VlmRequest) -> dict[str, Any]:
        """Model inputs for ``request``: token ids with each image's pad tokens, and their patches.

        The images (example first, then real) go through the processor together; its
        ``image_grid_thw`` has one row per image, in order, and so do the pad-token runs.
        """
        from PIL import Image

        shown = request.images()
        if not shown:
            raise TransportError("transformers backend: the request carries no picture")
        images = [Image.open(io.BytesIO(png)).convert("RGB") for _, png in shown]
        vision = self.image_processor(images=images, return_tensors="pt")
        grid = vision["image_grid_thw"]
        counts = [int(g.prod().item()) // (self._merge**2) for g in grid]
        text = qwen_chat_prompt(request.system, request.user, counts, [cap for cap, _ in shown])
        ids = self.tokenizer(text, return_tensors="pt", add_special_tokens=False)
        return {
            "input_ids": ids["input_ids"].to(self.device),
            "attention_mask": ids["attention_mask"].to(self.device),
            "pixel_values": vision["pixel_values"].to(self.device, dtype=self.model.dtype),
            "image_grid_thw": grid.to(self.device),
        }

    def complete(self, request: VlmRequest) -> str:
        inputs = self.encode(request)
        try:
            with self._lock, self._torch.inference_mode():
                out = self.model.generate(
                    **inputs, max_new_tokens=self.max_new_tokens, do_sample=False, eos_token_id=self._eos,
                    pad_token_id=self._eos[0],
                )
        except (RuntimeError, ValueError) as exc:  # CUDA OOM, shape errors: no answer this time
            raise TransportError(f"generate failed: {type(exc).__name__}: {str(exc)[:200]}") from None
        new = out[0, inputs["input_ids"].shape[1]:]
        return str(self.tokenizer.decode(new, skip_special_tokens=True))
