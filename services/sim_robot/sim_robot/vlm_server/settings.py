"""The simulated VLM server's settings and the model each box convention is served as."""

from __future__ import annotations

from typing import Self

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from shared.boxes import QWEN_FACTOR, QWEN_MAX_PIXELS, QWEN_MIN_PIXELS, BoxConvention

DEFAULT_MODELS: dict[BoxConvention, str] = {
    BoxConvention.QWEN25: "qwen2.5-vl-7b-instruct",
    BoxConvention.QWEN3: "qwen3-vl-8b-instruct",
    BoxConvention.GEMINI: "gemini-2.5-flash",
    BoxConvention.NORMALIZED: "langnav-sim-normalized",
    BoxConvention.PIXELS: "langnav-sim-pixels",
}
"""The model each convention is served as by default: a name the vlm proxy guesses it from."""


class VlmServerSettings(BaseModel):
    """Settings of the simulated VLM server."""

    model_config = ConfigDict(extra="forbid")

    model: str | None = None
    """Served model id; unset means the convention's ``DEFAULT_MODELS`` entry."""
    convention: BoxConvention = BoxConvention.QWEN25
    """Box convention (and JSON key) of the answers."""
    box_jitter_px: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    """Standard deviation of the Gaussian noise added to each box edge, in source pixels."""
    miss_rate: float = Field(default=0.0, ge=0.0, le=1.0)
    """Probability of answering "not visible" although the target is visible."""
    seed: int | None = Field(default=None, ge=0)
    """Seed of the jitter and miss draws; unset means a fresh one per server."""
    min_pixels: int = Field(default=QWEN_MIN_PIXELS, ge=QWEN_FACTOR * QWEN_FACTOR)
    max_pixels: int = Field(default=QWEN_MAX_PIXELS, ge=QWEN_FACTOR * QWEN_FACTOR)
    # Extra descriptive text per label (e.g. the world file's), added to the built-in one.
    descriptions: dict[str, str] = Field(default_factory=dict)
    builtin_descriptions: bool = True
    match_threshold: float = 0.38
    word_match_bonus: float = 0.25
    max_image_bytes: int = Field(default=20_000_000, ge=1)
    min_visible_pixels: int = Field(default=150, ge=1)
    """An object covering fewer pixels of the frame is not seen (a real model misses it too)."""
    min_visible_side_px: float = Field(default=6.0, ge=1.0)
    """Nor is one whose box is narrower or shorter than this (pixels of the frame)."""

    @field_validator("descriptions")
    @classmethod
    def _labels_not_blank(cls, value: dict[str, str]) -> dict[str, str]:
        if any(not label.strip() for label in value):
            raise ValueError("description labels must not be blank")
        return value

    @model_validator(mode="after")
    def _pixel_budget(self) -> Self:
        if self.min_pixels > self.max_pixels:
            raise ValueError("min_pixels must not exceed max_pixels")
        return self

    @property
    def served_model(self) -> str:
        """Return the model id requests must name."""
        return self.model if self.model is not None else DEFAULT_MODELS[self.convention]
