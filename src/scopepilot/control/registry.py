"""Controllers by name: every one is a pure function (obs, scope, memory, camera, params) → LensCommand."""

from __future__ import annotations

from typing import Annotated, Callable, Union

from pydantic import Field

from scopepilot.control.aehr import AehrParams, aehr_control
from scopepilot.control.ibvs import IbvsParams, ibvs_control
from scopepilot.control.space_vector_controller import SpaceVectorControllerParams, space_vector_control

ControllerParams = Annotated[Union[SpaceVectorControllerParams, AehrParams, IbvsParams],
                             Field(discriminator="kind")]

CONTROLLERS: dict[str, tuple[type, Callable]] = {
    "space-vector": (SpaceVectorControllerParams, space_vector_control),
    "aehr": (AehrParams, aehr_control),
    "ibvs": (IbvsParams, ibvs_control),
}


def control_law(kind: str) -> Callable:
    """The pure control function of controller ``kind``."""
    try:
        return CONTROLLERS[kind][1]
    except KeyError:
        raise ValueError(f"controller: unknown controller {kind!r}; choose one of {sorted(CONTROLLERS)}") from None
