"""Types every schema shares: bounded strict ids and the error body of every 4xx answer."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, StrictInt

MAX_ID = 2**31 - 1
"""The largest id the schema's INTEGER columns hold on every database (PostgreSQL's integer
is 4 bytes, SQLite's up to 8); ids are 1 … MAX_ID, and so are seeds and offsets that are
stored or compared with such a column."""

REQUEST_CONFIG = ConfigDict(extra="forbid", strict=True)
"""Config of every JSON request body: unknown fields refused, and no lax coercion (`true` is
not 1.0, `"3"` is not 3) — what the OpenAPI document says is exactly what is accepted."""

RowId = Annotated[StrictInt, Field(ge=1, le=MAX_ID)]
"""A database id in a request body: a JSON integer (not `true`, not `"3"`, not 3.0)."""


class FieldError(BaseModel):
    """One schema violation of a request (pydantic's error, as JSON)."""

    loc: list[str | int] = Field(description="where: 'body', 'query', 'path' then the field names / indices")
    msg: str
    type: str
    input: Any = None
    ctx: dict[str, Any] | None = None


class ErrorBody(BaseModel):
    """The body of every error answer: one readable sentence, naming the row / field."""

    detail: str = Field(description="what was expected and what arrived")
    errors: list[FieldError] | None = Field(
        default=None, description="on a 422 for a request that does not match its schema: each violation")
    header: list[str] | None = Field(
        default=None, description="on a 422 of a measurement preview: the CSV's header fields, when its header "
                                  "line could be read (to choose a column map)")
