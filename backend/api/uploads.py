"""Reading an upload from the request stream: the HTTP plumbing every upload route shares.

Multipart bodies go through Starlette's streaming parser with a byte limit on the file
parts (413 as soon as they pass it, never after buffering the whole body); JSON bodies are
read chunk by chunk under the same limit and parsed by robocal's bounded reader off the
event loop. Client file names are for messages only, never paths.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import Request
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError
from starlette.datastructures import FormData, UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from robocal.io.bounded_json import parse_json

from ..errors import BadInput, TooLarge
from ..schemas.campaigns import CsvUploadOptions

FIELD_PART_LIMIT = 64 * 1024  # bytes of one non-file form field

#: the form fields that may go with a measurement CSV (besides its file part)
CSV_FORM_FIELDS = tuple(CsvUploadOptions.model_fields)
#: the multipart body of a measurement CSV (upload and preview), for the OpenAPI document
CSV_FORM_SCHEMA = {"schema": {"type": "object", "additionalProperties": False, "required": ["file"], "properties": {
    "file": {"type": "string", "format": "binary", "description": "measurement CSV (UTF-8)"},
    "columns": {"type": "string", "description": "JSON column map (robocal ColumnMap.from_mapping)"},
    "length_unit": {"type": "string", "default": "mm"}, "angle_unit": {"type": "string", "default": "deg"},
    "joint_unit": {"type": "string", "description": "default: angle_unit"},
    "delimiter": {"type": "string", "description": "',', ';' or 'tab'; default: sniffed from the header"},
    "decimal": {"type": "string", "default": "."},
    "format": {"type": "string", "enum": ["auto", "tracker-grid", "ipa-6d", "default"], "default": "auto"}}}}


def too_large(limit: int) -> TooLarge:
    return TooLarge(f"upload larger than the limit of {limit} bytes ({limit / 2**20:.3g} MB, "
                    f"ROBOCAL_UPLOAD_LIMIT_MB): split the file into several uploads")


class LimitedMultiPart(MultiPartParser):
    """Starlette's streaming multipart parser, stopping once the file parts together pass
    `limit` bytes. Subclasses may redirect each file part (see `on_headers_finished`)."""

    def __init__(self, request: Request, limit: int, *, max_files: int = 1, max_fields: int = 8) -> None:
        super().__init__(request.headers, request.stream(), max_files=max_files, max_fields=max_fields,
                         max_part_size=FIELD_PART_LIMIT)
        self.limit, self.file_bytes = limit, 0

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        if self._current_part.file is not None:
            self.file_bytes += end - start
            if self.file_bytes > self.limit:
                raise too_large(self.limit)
        super().on_part_data(data, start, end)


def check_length(request: Request, limit: int, slack: int = 0) -> None:
    """Refuse at once when the declared body size already passes the limit."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit + slack:
        raise too_large(limit)


async def parse_multipart(parser: LimitedMultiPart, request: Request, limit: int, n_fields: int) -> FormData:
    """Run `parser` over the request; malformed bodies are a 422 naming the problem."""
    check_length(request, limit, slack=n_fields * FIELD_PART_LIMIT + 4096)
    try:
        return await parser.parse()
    except MultiPartException as exc:
        raise BadInput(f"multipart body: {exc}") from None


async def read_form(request: Request, limit: int, *, max_fields: int) -> FormData:
    """A multipart form of one file part (spooled) and at most `max_fields` fields."""
    return await parse_multipart(LimitedMultiPart(request, limit, max_fields=max_fields), request, limit, max_fields)


async def read_json(request: Request, limit: int) -> Any:
    """A JSON body under `limit` bytes, bounded in depth and integer length."""
    check_length(request, limit)
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > limit:
            raise too_large(limit)
    try:  # robocal's `parse_json`, off the event loop
        return await run_in_threadpool(parse_json, bytes(body))
    except ValueError as exc:
        raise BadInput(f"JSON body: {exc}") from None


def display_name(filename: str | None, default: str = "upload.csv") -> str:
    """The client's file name for messages only (never a path): last component, printable."""
    name = re.split(r"[\\/]", filename or "")[-1]
    name = re.sub(r"[^\w.\- ()]+", "_", name).strip()[:100]
    return name or default


def csv_form(form: FormData) -> tuple[UploadFile, CsvUploadOptions]:
    """The file part and the options of a measurement-CSV form; 422 naming the bad field."""
    file = form.get("file")
    if not isinstance(file, UploadFile):
        raise BadInput("file: missing, expected the CSV as a file part named 'file'")
    fields = {k: v for k, v in form.items() if k != "file" and v != ""}
    try:
        return file, CsvUploadOptions(**fields)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}, got {e['input']!r}" for e in exc.errors())
        raise BadInput(f"form field(s): {problems} (expected 'file' and some of {list(CSV_FORM_FIELDS)})") from None
