// What the drive's time plots draw besides their data (static/js/timemarks.js).
import { strict as assert } from "node:assert";
import { test } from "node:test";

import { stoppedStretches, warningGroups, whyNoEstimates, withGaps } from "../../static/js/timemarks.js";

test("a gap of more than three usual steps is a null in every series, nothing else is", () => {
  const { x, ys } = withGaps([0, 0.1, 0.2, 0.3, 2.0, 2.1], [[1, 2, 3, 4, 5, 6], [9, 9, 9, 9, 9, 9]]);
  assert.deepEqual(x, [0, 0.1, 0.2, 0.3, null, 2.0, 2.1]);
  assert.deepEqual(ys[0], [1, 2, 3, 4, null, 5, 6]);
  assert.equal(ys[1].length, 7);
  assert.deepEqual(withGaps([0, 1, 2, 3.5], [[1, 2, 3, 4]]).x, [0, 1, 2, 3.5], "1.5 steps: no gap");
  assert.deepEqual(withGaps([0, 5], [[1, 2]]).x, [0, 5], "too few samples to know a step");
});

test("stretches below the minimum speed merge over wheels and across short ones between", () => {
  const drop = (reason, start_s, end_s) => ({ reason, start_s, end_s });
  const drive = { wheels: {
    FL: { dropped: [drop("below_minimum_speed", 160.7, 161.8), drop("too_short", 161.8, 161.9),
                    drop("below_minimum_speed", 162.0, 163.3), drop("implausible_jump", 20, 21)] },
    RR: { dropped: [drop("below_minimum_speed", 160.6, 161.5), { reason: "below_minimum_speed" }] },
  } };
  assert.deepEqual(stoppedStretches(drive, ["FL", "RR"]), [{ start_s: 160.6, end_s: 163.3 }]);
  assert.deepEqual(stoppedStretches(drive, ["FR"]), [], "a wheel not shown adds nothing");
});

test("warnings close in time share a label naming their wheels in wheel order", () => {
  const warn = (t) => ({ status: "warning", warning_at_s: t });
  const groups = warningGroups({ wheels: { RR: warn(14.0), FL: warn(14.2), FR: warn(16.0), RL: warn(90) } }, 3);
  assert.deepEqual(groups.map((g) => g.wheels), [["FL", "FR", "RR"], ["RL"]]);
  assert.deepEqual([groups[0].t_s, groups[0].last_s], [14.0, 16.0]);
  assert.deepEqual(warningGroups({ wheels: { FL: { status: "ok", warning_at_s: null } } }, 3), []);
});

test("an empty track says why: too slow, too short, or failed", () => {
  const vehicle = { teeth: 43, rolling_radius_m: 0.295, effective_rolling_radius_m: 0.295 };
  const drive = { wheels: { FL: {}, RR: {} } };
  const series = (kmh) => ({ wheels: { FL: { t_s: kmh.map((_, i) => i), speed_kmh: kmh } } });
  // 200 events/s on 43 teeth: 29.2 rad/s, 8.6 m/s at 0.295 m: 31 km/h.
  const slow = whyNoEstimates(drive, vehicle, series([8, 0, 25, 30]), ["FL", "RR"]);
  assert.match(slow, /too slow\. An estimate needs at least 31 km\/h .* 43-tooth ring\); this drive never went faster than 30 km\/h/);
  const short = whyNoEstimates(drive, vehicle, series([20, 40, 40, 20]), ["FL", "RR"]);
  assert.match(short, /too short\..* 4 s or more; this drive spent 2 s above it/);
  const failed = whyNoEstimates({ wheels: { FL: { error: "x" } } }, vehicle, null, ["FL"]);
  assert.match(failed, /processing failed on FL/);
});
