"""MJCF text pieces and the one function that joins them into a model (MuJoCo's XML)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Mjcf:
    """Pieces of an MJCF model, each the children of one top-level element.

    ``asset`` (meshes), ``body`` (bodies for ``<worldbody>``), ``actuator``, ``equality``,
    ``contact`` (excludes/pairs), ``sensor``: paste each where its name says, or let
    :func:`scene_xml` do it.
    """

    asset: str = ""
    body: str = ""
    actuator: str = ""
    equality: str = ""
    contact: str = ""
    sensor: str = ""


def scene_xml(*pieces: Mjcf, timestep: float = 0.002, gravity: float = 9.81,
              table_friction: float = 0.5, name: str = "lift") -> str:
    """A model: the table (its top the plane z = 0, 1 m square) and ``pieces``.

    Elliptic friction cones and a high ``impratio`` keep grasps from creeping, as rubber
    pads do; multi-point convex contacts give flat faces their several contacts.
    """
    def join(field: str) -> str:
        return "\n".join(getattr(p, field) for p in pieces if getattr(p, field))

    return f"""<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:g}" gravity="0 0 {-gravity:g}" cone="elliptic" impratio="10"
          integrator="implicitfast">
    <flag multiccd="enable"/>
  </option>
  <asset>
{join("asset")}
  </asset>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="table" type="box" size="0.5 0.5 0.02" pos="0 0 -0.02"
          friction="{table_friction:g} 0.002 0.0001" condim="4" rgba="0.55 0.55 0.5 1"/>
{join("body")}
  </worldbody>
  <actuator>
{join("actuator")}
  </actuator>
  <equality>
{join("equality")}
  </equality>
  <contact>
{join("contact")}
  </contact>
  <sensor>
{join("sensor")}
  </sensor>
</mujoco>
"""
