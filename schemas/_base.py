"""Shared base for every wire model: frozen, strict about unknown fields."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

PROTOCOL_VERSION = 1

#: Identifiers end up inside Zenoh key expressions, so they may not contain
#: ``/``, ``*``, ``$``, ``?`` or ``#``.
IDENT_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"

RobotId = Annotated[str, Field(pattern=IDENT_PATTERN)]
TaskId = Annotated[str, Field(pattern=IDENT_PATTERN.replace("{0,63}", "{0,127}"))]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]


class Frozen(BaseModel):
    """Immutable value object; unknown fields are an error, not silently kept."""

    model_config = ConfigDict(frozen=True, extra="forbid")
