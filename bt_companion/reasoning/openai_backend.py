"""VLM backend for any OpenAI-compatible chat-completions server, through the openai SDK.

One client serves OpenAI, Gemini's OpenAI endpoint, vLLM, Ollama, llama.cpp's server and
LM Studio: only ``base_url``, ``model`` and the *name* of the environment variable that
holds the key differ, and those come from the run config. The SDK's defaults suit a chat
app, not a robot (a 600 s timeout and 2 retries): here the timeout is short and there is
at most one retry, because a late answer is worth nothing and the worker falls back to the
geometric reasoner meanwhile. The key is read from the environment when the client is
made and handed only to the SDK; it is never logged, printed or kept in a repr.
"""

from __future__ import annotations

import base64
import os
import re
from dataclasses import dataclass
from typing import Any, ClassVar
from urllib.parse import urlsplit

from bt_companion.errors import ConfigError
from bt_companion.reasoning.backends import REQUIRED
from bt_companion.reasoning.vlm import TransportError, VlmOptions, VlmReasonerBackend, VlmRequest
from bt_companion.settings import setting

RESPONSE_FORMATS = ("json_schema", "json_object", "none")
_ENV_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,127}$")


def check_env_name(backend: str, name: str) -> None:
    """An ``api_key_env`` must look like an environment variable's name.

    Anything else is most likely the key itself pasted in the wrong place, so the message
    never shows it.
    """
    if not _ENV_NAME.match(name):
        raise ConfigError(f"{backend} backend: api_key_env must be the name of an environment variable "
                          f"(letters, digits, _), got a str of {len(name)} characters (never put the key itself here)")


def check_base_url(backend: str, url: str) -> None:
    """``base_url`` must be an http(s) URL with a host and a valid port: checked here, not by the SDK's transport."""
    try:
        parts = urlsplit(url)
        port_ok = parts.port is None or parts.port > 0  # .port raises ValueError on a bad port
    except ValueError:
        port_ok = False
        parts = None
    shown = url if len(url) <= 200 and url.isprintable() else f"a str of {len(url)} characters"
    if parts is None or parts.scheme not in ("http", "https") or not parts.hostname or not port_ok \
            or any(c.isspace() for c in url):
        raise ConfigError(f"{backend} backend: base_url must be an http:// or https:// URL with a host "
                          f"(e.g. http://127.0.0.1:8000/v1), got {shown!r}")


@dataclass(frozen=True)
class OpenAIOptions(VlmOptions):
    """A profile's options for ``backend: openai``."""

    model: str = setting(REQUIRED, "the model's name on the server")
    base_url: str | None = setting(None, "the server's URL (e.g. http://127.0.0.1:8000/v1); null: api.openai.com")
    api_key_env: str | None = setting(
        None, "name of the environment variable that holds the key (never the key); null: a local server"
    )
    timeout_s: float = setting(2.5, "per-request timeout (s)", above=0.0, maximum=120.0)
    max_retries: int = setting(1, "retries of a failed request", minimum=0, maximum=1)
    temperature: float = setting(0.0, "sampling temperature (the API's range)", minimum=0.0, maximum=2.0)
    max_tokens: int = setting(1024, "longest answer (tokens)", minimum=1, maximum=1_000_000)
    response_format: str = setting("json_schema", "how the answer's JSON is asked for", choices=RESPONSE_FORMATS)


class OpenAIReasonerBackend(VlmReasonerBackend):
    """Any OpenAI-compatible chat-completions server (OpenAI, Gemini's endpoint, vLLM, Ollama...)."""

    Options: ClassVar[type] = OpenAIOptions

    def default_deadline_s(self, options: Any) -> float:
        return float(options.timeout_s * (1 + options.max_retries) + 0.5)

    def client(self, options: Any) -> OpenAIBackend:
        return OpenAIBackend(**self.client_options(options))


class OpenAIBackend:
    """Chat completions with the pictures as base64 PNG data URLs and a JSON-schema answer.

    ``response_format``: ``json_schema`` (structured output, reasoning first; OpenAI, vLLM,
    Ollama, llama.cpp, LM Studio, Gemini's endpoint), ``json_object`` for servers that only
    know JSON mode, ``none`` for servers that know neither (the prompt still asks for JSON
    and the parser is strict either way). ``http_client`` is for tests and proxies.
    """

    def __init__(
        self,
        *,
        base_url: str | None,
        model: str,
        api_key_env: str | None = None,
        timeout_s: float = 2.5,
        max_retries: int = 1,
        temperature: float = 0.0,
        max_tokens: int = 1024,
        response_format: str = "json_schema",
        http_client: Any = None,
    ) -> None:
        import openai  # optional dependency (extra "vlm"): imported only when used

        if not model:
            raise ConfigError("openai backend: 'model' is required")
        if not 0 <= max_retries <= 1:
            raise ConfigError(f"openai backend: max_retries must be 0 or 1, got {max_retries}")
        if not timeout_s > 0:
            raise ConfigError(f"openai backend: timeout_s must be > 0, got {timeout_s}")
        if response_format not in RESPONSE_FORMATS:
            raise ConfigError(
                f"openai backend: response_format must be one of {list(RESPONSE_FORMATS)}, got {response_format!r}"
            )
        if base_url is not None:
            check_base_url("openai", base_url)
        if api_key_env:
            check_env_name("openai", api_key_env)
            key = os.environ.get(api_key_env)
            if not key:
                raise ConfigError(f"openai backend: environment variable {api_key_env} (the API key) is not set")
        else:
            # Local servers (vLLM, Ollama, llama.cpp) ignore the key but the SDK wants one; an
            # explicit dummy also stops the SDK from falling back to OPENAI_API_KEY silently.
            key = "EMPTY"
        self.model = model
        self.base_url = base_url
        self.api_key_env = api_key_env
        self.name = f"openai:{model}"
        self._temperature = temperature
        self._max_tokens = max_tokens
        self._response_format = response_format
        # ValueError: a body that is not JSON, or not a chat completion (json, pydantic).
        self._errors = (openai.APIError, openai.OpenAIError, ValueError)
        self._secret = key if api_key_env else None
        self._client = openai.OpenAI(
            api_key=key,
            base_url=base_url,
            timeout=timeout_s,
            max_retries=max_retries,
            http_client=http_client,
        )

    def __repr__(self) -> str:
        return f"OpenAIBackend(model={self.model!r}, base_url={self.base_url!r}, api_key_env={self.api_key_env!r})"

    def _format(self, request: VlmRequest) -> dict[str, Any] | None:
        if self._response_format == "json_schema":
            return {
                "type": "json_schema",
                "json_schema": {"name": request.schema_name, "schema": request.schema, "strict": True},
            }
        if self._response_format == "json_object":
            return {"type": "json_object"}
        return None

    def build_messages(self, request: VlmRequest) -> list[dict[str, Any]]:
        """System text, then the user's text and the pictures as ``data:image/png;base64`` URLs:
        the example's first and the real one second, each after a text part that says which."""
        content: list[dict[str, Any]] = [{"type": "text", "text": request.user}]
        for caption, png in request.images():
            if caption:
                content.append({"type": "text", "text": caption})
            url = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
            content.append({"type": "image_url", "image_url": {"url": url}})
        return [
            {"role": "system", "content": request.system},
            {"role": "user", "content": content},
        ]

    def complete(self, request: VlmRequest) -> str:
        kwargs: dict[str, Any] = {
            "model": self.model,
            "messages": self.build_messages(request),
            "temperature": self._temperature,
            "max_tokens": self._max_tokens,
        }
        fmt = self._format(request)
        if fmt is not None:
            kwargs["response_format"] = fmt
        try:
            completion = self._client.chat.completions.create(**kwargs)
        except self._errors as exc:
            raise TransportError(f"{type(exc).__name__}: {_short(_scrub(str(exc), self._secret))}") from None
        choices = getattr(completion, "choices", None)
        if not choices:
            raise TransportError("the server answered with no choices")
        return choices[0].message.content or ""

    def close(self) -> None:
        self._client.close()


def _scrub(text: str, secret: str | None) -> str:
    """Remove the key from a server's error text (some servers echo what they were sent)."""
    return text.replace(secret, "***") if secret else text


def _short(text: str, n: int = 200) -> str:
    one = " ".join(text.split())
    return one if len(one) <= n else one[: n - 3] + "..."
