"""VLM backend for Google's Gemini API through the native google-genai SDK.

Gemini is also reachable through its OpenAI-compatible endpoint (the openai backend);
the native SDK is offered because it takes the JSON schema as ``response_json_schema``
and the image as an inline part without a data URL. Its defaults retry five times; here
a request is tried once (``HttpRetryOptions(attempts=1)``, or twice with
``max_retries: 1``) with a short timeout, for the same reason as the openai backend: a late
answer is worth nothing. The key comes from the environment variable the config names
(``GEMINI_API_KEY`` by default) and is never logged.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, ClassVar

from bt_companion.errors import ConfigError
from bt_companion.reasoning.backends import REQUIRED
from bt_companion.reasoning.openai_backend import check_base_url, check_env_name
from bt_companion.reasoning.vlm import TransportError, VlmOptions, VlmReasonerBackend, VlmRequest
from bt_companion.settings import setting


@dataclass(frozen=True)
class GeminiOptions(VlmOptions):
    """A profile's options for ``backend: gemini``."""

    model: str = setting(REQUIRED, "the Gemini model's name (e.g. gemini-2.5-flash-lite)")
    api_key_env: str = setting("GEMINI_API_KEY", "name of the environment variable that holds the key (never the key)")
    base_url: str | None = setting(None, "another API endpoint (a proxy); null: Google's")
    timeout_s: float = setting(2.5, "per-request timeout (s)", above=0.0, maximum=120.0)
    max_retries: int = setting(0, "retries of a failed request", minimum=0, maximum=1)
    temperature: float = setting(0.0, "sampling temperature (the API's range)", minimum=0.0, maximum=2.0)
    max_tokens: int = setting(1024, "longest answer (tokens)", minimum=1, maximum=1_000_000)


class GeminiReasonerBackend(VlmReasonerBackend):
    """Google's Gemini API through the native google-genai SDK."""

    Options: ClassVar[type] = GeminiOptions

    def default_deadline_s(self, options: Any) -> float:
        return float(options.timeout_s * (1 + options.max_retries) + 0.5)

    def client(self, options: Any) -> GeminiBackend:
        return GeminiBackend(**self.client_options(options))


class GeminiBackend:
    """``models.generate_content`` with inline PNG parts (example, then real) and a JSON-schema answer.

    ``http_client`` (an httpx or httpx2 ``Client``) goes to ``HttpOptions.httpx_client``:
    tests pass one with a mock transport, deployments may pass one with a proxy.
    """

    def __init__(
        self,
        *,
        model: str,
        api_key_env: str = "GEMINI_API_KEY",
        base_url: str | None = None,
        timeout_s: float = 2.5,
        max_retries: int = 0,
        temperature: float = 0.0,
        max_tokens: int = 1024,
        http_client: Any = None,
    ) -> None:
        from google import genai  # optional dependency (extra "vlm"): imported only when used
        from google.genai import errors, types

        if not model:
            raise ConfigError("gemini backend: 'model' is required")
        if not 0 <= max_retries <= 1:
            raise ConfigError(f"gemini backend: max_retries must be 0 or 1, got {max_retries}")
        if not timeout_s > 0:
            raise ConfigError(f"gemini backend: timeout_s must be > 0, got {timeout_s}")
        if not api_key_env:
            raise ConfigError("gemini backend: 'api_key_env' must name the environment variable of the key")
        check_env_name("gemini", api_key_env)
        if base_url is not None:
            check_base_url("gemini", base_url)
        key = os.environ.get(api_key_env)
        if not key:
            raise ConfigError(f"gemini backend: environment variable {api_key_env} (the API key) is not set")
        self.model = model
        self.api_key_env = api_key_env
        self.name = f"gemini:{model}"
        self._types = types
        self._errors: tuple[type[BaseException], ...] = (errors.APIError, OSError, ValueError)
        self._secret = key
        self._config_kwargs = {"temperature": temperature, "max_output_tokens": max_tokens}
        http_options = types.HttpOptions(
            base_url=base_url,
            timeout=max(1, round(timeout_s * 1000)),  # milliseconds
            retry_options=types.HttpRetryOptions(attempts=1 + max_retries),
            httpx_client=http_client,
        )
        self._client = genai.Client(api_key=key, http_options=http_options)

    def __repr__(self) -> str:
        return f"GeminiBackend(model={self.model!r}, api_key_env={self.api_key_env!r})"

    def complete(self, request: VlmRequest) -> str:
        types = self._types
        config = types.GenerateContentConfig(
            system_instruction=request.system,
            response_mime_type="application/json",
            response_json_schema=request.schema,
            **self._config_kwargs,
        )
        # The pictures (example first, each after its caption), then the user's text, as before
        # with a single picture: Gemini's guide puts an image ahead of the text that asks about it.
        contents: list[Any] = []
        for caption, png in request.images():
            if caption:
                contents.append(caption)
            contents.append(types.Part.from_bytes(data=png, mime_type="image/png"))
        contents.append(request.user)
        try:
            response = self._client.models.generate_content(model=self.model, contents=contents, config=config)
        except self._errors as exc:
            text = " ".join(str(exc).replace(self._secret, "***").split())[:200]
            raise TransportError(f"{type(exc).__name__}: {text}") from None
        except Exception as exc:  # the SDK wraps its transport's errors unevenly (httpx, httpx2, anyio)
            if type(exc).__module__.split(".")[0] in ("httpx", "httpx2", "httpcore", "anyio", "google"):
                raise TransportError(f"{type(exc).__name__}: request failed") from None
            raise
        return response.text or ""
