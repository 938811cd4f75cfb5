"""A hopper case on LIGGGHTS 3.8: the deck writer (`dem.liggghts.deck`) and the reader of a
finished run (`dem.liggghts.results`). The dump parsers are `dem.averaging.liggghts`."""

from dem.liggghts.deck import (DeckOptions, Deck, n_particles_for, processor_grid, project_time_step,
                               write_deck)
from dem.liggghts.results import (LiggghtsRun, dem_side_arrays, discharge_rate, read_discharge_record,
                                  read_run, settled_bulk_density)

__all__ = ["DeckOptions", "Deck", "LiggghtsRun", "dem_side_arrays", "discharge_rate", "n_particles_for",
           "processor_grid", "project_time_step", "read_discharge_record", "read_run", "settled_bulk_density",
           "write_deck"]
