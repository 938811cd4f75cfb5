"""A hopper case on LIGGGHTS 3.8: the deck writer (`dem.liggghts.deck`) and the reader of a
finished run (`dem.liggghts.results`). The dump parsers are `dem.averaging.liggghts`."""

from dem.liggghts.deck import DeckOptions, Deck, processor_grid, project_time_step, write_deck
from dem.liggghts.results import (LiggghtsRun, dem_side_arrays, discharge_run, read_discharge_table, read_run,
                                  settled_bulk_density)

__all__ = ["DeckOptions", "Deck", "LiggghtsRun", "dem_side_arrays", "discharge_run", "processor_grid",
           "project_time_step", "read_discharge_table", "read_run", "settled_bulk_density", "write_deck"]
