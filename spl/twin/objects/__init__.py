"""The twin's objects, one module per kind, each owning where its objects go and how they are meshed.

`build_world` (spl/twin/world.py) runs `STEPS` in this order, then per session `traffic`'s parked
cars and pedestrians: every step draws from the world's one random generator, so the order is
part of the world. `context.py` holds what the steps share (`Placement`: the corridor, what earlier
steps placed, `mesh` for a batch of solids); sizes and densities are named in spl/twin/layout.py or
are `TwinConfig` fields. A new kind is a module here with a `place_<kind>(p)` step and its entry in
`STEPS` (docs/architecture.md).
"""

from spl.twin.objects.buildings import place_buildings
from spl.twin.objects.bushes import place_bushes
from spl.twin.objects.context import Placement, frames_along
from spl.twin.objects.furniture import place_furniture
from spl.twin.objects.poles import place_poles
from spl.twin.objects.traffic import place_session_cars_and_pedestrians
from spl.twin.objects.trees import place_trees
from spl.twin.objects.walls_and_fences import place_linear

#: The static world's steps after the poles (which return the pole table), in their drawing order.
STEPS = (place_buildings, place_trees, place_bushes, place_linear, place_furniture)

__all__ = ["STEPS", "Placement", "frames_along", "place_poles", "place_session_cars_and_pedestrians"]
