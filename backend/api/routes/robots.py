"""Routes for robots: built-in names, create, list, read, edit (versioned once locked)."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from ...schemas.robots import RobotCreate, RobotList, RobotRead, RobotUpdate
from ...services import robots as service
from ..deps import SessionDep, WriteGuard
from ..params import RobotIdPath
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, tags=["robots"])


@router.get("/api/robots/builtin", summary="Names of the built-in robots", response_model=list[str])
def builtin_robots() -> list[str]:
    """The robots shipped with robocal, usable as `{"builtin": name}` in `POST /api/robots`."""
    return service.builtin_names()


@router.post("/api/robots", summary="Create a robot", status_code=status.HTTP_201_CREATED,
             response_model=RobotRead, dependencies=[WriteGuard],
             responses={422: {"description": "unknown built-in or a malformed robot file / table / URDF (names the "
                                             "field, joint or link)"}})
def create_robot(body: RobotCreate, session: SessionDep) -> RobotRead:
    """From a built-in (optional tool override, mm / deg), a robocal robot file, a DH/MDH
    table, or a URDF (its serial chain; the text is kept for the URDF export unless converted
    to MDH). The new robot is version 1 of its own lineage."""
    return service.create_robot(session, body=body)


@router.get("/api/robots", summary="List robots", response_model=RobotList)
def list_robots(session: SessionDep) -> RobotList:
    """Every robot version, oldest first."""
    items = service.list_robots(session)
    return RobotList(items=items, count=len(items))


@router.get("/api/robots/{robot_id}", summary="Read a robot", response_model=RobotRead,
            responses={404: {"description": "unknown robot id"}})
def get_robot(robot_id: RobotIdPath, session: SessionDep) -> RobotRead:
    """One robot version with its robot file, parameters (mm / deg) and joint limits."""
    return service.get_robot(session, robot_id=robot_id)


@router.put("/api/robots/{robot_id}", summary="Edit a robot", response_model=RobotRead, dependencies=[WriteGuard],
            responses={200: {"description": "edited in place (not yet used by a run)"},
                       201: {"description": "the robot was locked: a new version of its lineage", "model": RobotRead},
                       404: {"description": "unknown robot id"},
                       409: {"description": "the edit would change the joint count of a robot with campaigns"},
                       422: {"description": "a malformed robot file, an unknown controller profile or one that "
                                            "cannot take the arm, a compensable name it cannot hold (names the "
                                            "key and the name)"}})
def update_robot(robot_id: RobotIdPath, body: RobotUpdate, session: SessionDep, response: Response) -> RobotRead:
    """Replace the robot file, or change its controller profile and/or compensable set. While
    no run used the robot it is edited in place (200); once locked, the edit becomes a new
    version (same `lineage_id`, `version + 1`, 201)."""
    robot, created = service.update_robot(session, robot_id=robot_id, body=body)
    if created:
        response.status_code = status.HTTP_201_CREATED
    return robot
