"""Typed path and query parameters shared by the routers.

Every database id the API accepts is bounded to what the schema's INTEGER columns hold on
every database (`MAX_ID`): a larger number is not an id of anything, and binding it to the
database would overflow (a 500 on PostgreSQL) instead of answering 422.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query

from ..schemas.common import MAX_ID

RobotIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="robot id")]
CampaignIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="campaign id")]
RunIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="run id")]
JobIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="job id")]

RobotIdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID, description="only those of this robot version")]
RunIdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID, description="a run id")]
CampaignIdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID, description="only those of this campaign")]
LabelRobotIdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID, description="labelled as this robot version's "
                                                                        "controller profile labels them")]
