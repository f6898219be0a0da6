"""Every table, for whatever needs the whole schema at once (the migrations, the app's start).

A domain's models name another domain's table by its name (``ForeignKey("calibration.id")``)
without importing it, so the arrows between domains keep pointing one way; importing this
module puts every table in the metadata, which resolves those names.
"""

import app.audit.models
import app.auth.models
import app.calibrations.models
import app.campaigns.models
import app.drives.models
import app.judgements.models
import app.markers.models
import app.reprocessing.models
import app.vehicles.models
import app.worker.models  # noqa: F401
