"""The vehicle's performance table, measured on the simulated vehicle, and the cost of a leg.

Nothing here is fitted by hand: `build_table` runs short trial missions through the firmware's
own navigator and commander on `sim_backend`'s SimVehicle (holds in every domain, straight and
turning legs at several commanded speeds, take-offs and landings on land and on water, climbs,
dives and every domain transition the interlocks allow) and records the battery model's energy
and the time of every item. A plan's budget is then a sum over its legs of these measured
costs (missions/validate.py). Change a firmware parameter (say MPC_XY_CRUISE) and the table is
measured again, so the budget follows the vehicle, not a constant.

Modules: `runner` (items through the navigator on a SimVehicle), `table` (the measured table
and its interpolation), `trials` (the trial missions that measure it), `cache` (tables on disk
and in memory).
"""

from missions.performance.cache import (
    CACHE_ENV,
    NOT_MEASURED,
    TABLE_VERSION,
    TableCache,
    cache_dir,
    performance_table,
    table_key,
)
from missions.performance.runner import (
    Mark,
    Trace,
    floating_up,
    local_item,
    make_params,
    run_items,
)
from missions.performance.table import Cost, PerformanceTable, TravelPoint
from missions.performance.trials import build_table

__all__ = ["CACHE_ENV", "NOT_MEASURED", "TABLE_VERSION", "Cost", "Mark", "PerformanceTable",
           "TableCache", "Trace", "TravelPoint", "build_table", "cache_dir", "floating_up",
           "local_item", "make_params", "performance_table", "run_items", "table_key"]
