"""Damage campaigns: thousands of flights of one scenario across damage, vehicle and sensing.

:mod:`.spec` reads a campaign file into its runs (a fixed order, stable run ids) and turns a
run into a scenario or an ordinary scenario file; :mod:`.rows` flies a run and returns its row.
The engine that distributes the runs, the result store, the summary and the figures call only
these, so another way of flying a run (a batch engine) changes neither the spec nor the rows.
"""

from fts_aerial.campaign.rows import ROW_KEYS, fly, fly_chunk
from fts_aerial.campaign.spec import (Campaign, Recovery, RunSpec, builtin_campaigns,
                                      export_run, load_campaign)

__all__ = ['Campaign', 'Recovery', 'RunSpec', 'ROW_KEYS', 'builtin_campaigns', 'export_run',
           'fly', 'fly_chunk', 'load_campaign']
