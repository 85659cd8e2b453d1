"""The session database's schema, versioned with ``PRAGMA user_version``.

Each entry of MIGRATIONS takes the database from version i to i + 1; a database is brought
up to date when it is opened. A database from a newer fintwin is refused, not touched.
"""

from __future__ import annotations

# measured and predicted channels of a sample row, in the order of the table's columns
MEAS = ("ax", "ay", "az", "gx", "gy", "gz")
PRED = (
    "p_ax",
    "p_ay",
    "p_az",
    "p_gx",
    "p_gy",
    "p_gz",
    "p_thrust",
    "p_speed",
    "p_u",
    "p_v",
    "p_r",
    "p_x",
    "p_y",
    "p_heading",
    "p_phase",
    "p_qs_accel",
)
# the ``pred`` fields of a sample message (docs/api.md) that PRED[6:] hold (PRED[:6]: its accel and gyro)
PRED_KEYS = (
    "thrust_N",
    "speed_m_s",
    "u_m_s",
    "v_m_s",
    "r_rad_s",
    "x_m",
    "y_m",
    "heading_rad",
    "phase",
    "quasi_static_accel_m_s2",
)
SAMPLE_COLUMNS = ("session_id", "seq", "t_s", "sess_s", "phase", *MEAS, *PRED, "p_extra")
# channels kept at reduced resolution (min/max per bucket) for long time ranges
SUMMARY_CHANNELS = ("phase", *MEAS, *PRED[:8], "p_x", "p_y", "p_heading", "p_qs_accel")

V1 = """
CREATE TABLE session (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    notes TEXT NOT NULL DEFAULT '',
    state TEXT NOT NULL CHECK (state IN ('recording', 'done', 'interrupted')),
    started_wall REAL NOT NULL,
    ended_wall REAL,
    link_url TEXT NOT NULL DEFAULT '',
    hello TEXT,                 -- the robot's HELLO, JSON
    model TEXT NOT NULL,        -- variant, flags and parameters of the prediction, JSON
    samples INTEGER NOT NULL DEFAULT 0,
    first_s REAL,               -- session time (sess_s) of the first and last sample
    last_s REAL
);
CREATE TABLE sample (
    session_id INTEGER NOT NULL REFERENCES session(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    t_s REAL NOT NULL,          -- the robot's clock
    sess_s REAL NOT NULL,       -- session time: the robot's clock made monotonic across reboots
    phase REAL,
    ax REAL, ay REAL, az REAL, gx REAL, gy REAL, gz REAL,
    p_ax REAL, p_ay REAL, p_az REAL, p_gx REAL, p_gy REAL, p_gz REAL,
    p_thrust REAL, p_speed REAL, p_u REAL, p_v REAL, p_r REAL,
    p_x REAL, p_y REAL, p_heading REAL, p_phase REAL, p_qs_accel REAL,
    p_extra BLOB,               -- float32: the prediction's six joint angles (deg) and fin forces (N)
    PRIMARY KEY (session_id, seq)
) WITHOUT ROWID;
CREATE INDEX sample_time ON sample (session_id, sess_s);
CREATE TABLE fin (
    session_id INTEGER NOT NULL REFERENCES session(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    t_s REAL NOT NULL,
    sess_s REAL NOT NULL,
    cycle INTEGER NOT NULL,
    l1 REAL, l2 REAL, l3 REAL, r1 REAL, r2 REAL, r3 REAL,    -- degrees, as commanded
    PRIMARY KEY (session_id, seq)
) WITHOUT ROWID;
CREATE TABLE event (
    session_id INTEGER NOT NULL REFERENCES session(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    wall_s REAL NOT NULL,
    sess_s REAL,                -- session time of the last sample before it
    kind TEXT NOT NULL,
    data TEXT NOT NULL,         -- the event, JSON
    PRIMARY KEY (session_id, seq)
) WITHOUT ROWID;
CREATE TABLE summary (          -- min/max per bucket, for charts of long time ranges
    session_id INTEGER NOT NULL REFERENCES session(id) ON DELETE CASCADE,
    bucket_s REAL NOT NULL,
    data BLOB NOT NULL,         -- float64 (buckets, 2 + 2 * channels): t_min, t_max, then min and max
    PRIMARY KEY (session_id, bucket_s)
) WITHOUT ROWID;
CREATE TABLE track (            -- a video track (Tracker), aligned to the session
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES session(id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    source TEXT NOT NULL,       -- the file's name
    imported_wall REAL NOT NULL,
    offset_s REAL NOT NULL,     -- session time = track time + offset
    aligned_by TEXT NOT NULL,   -- 'given' or 'cross-correlation'
    score REAL,                 -- the correlation at the chosen offset
    data BLOB NOT NULL          -- float64 (points, 8): t x y vx vy ax ay a_forward
);
"""

# A recording cut short by a storage fault (a full disk) says where and why; the session knows
# the profile that predicted it; the file says it is fintwin's (PRAGMA application_id).
V2 = """
ALTER TABLE session ADD COLUMN cut_s REAL;          -- session time of the last sample kept
ALTER TABLE session ADD COLUMN cut_reason TEXT;     -- why the recording stopped there
ALTER TABLE session ADD COLUMN profile TEXT;        -- the calibrated profile that predicted, if any
"""

# Annotations: time-stamped notes a user drops on a session (live or in a replay).
V3 = """
CREATE TABLE annotation (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES session(id) ON DELETE CASCADE,
    sess_s REAL NOT NULL,       -- session time it points at
    t_s REAL,                   -- the robot's clock at that time (what the charts' x axis shows)
    wall_s REAL NOT NULL,       -- when it was written (Unix time)
    author TEXT NOT NULL,       -- the name of the client that wrote it
    text TEXT NOT NULL
);
CREATE INDEX annotation_time ON annotation (session_id, sess_s);
"""

APPLICATION_ID = 0x46545731  # "FTW1": PRAGMA application_id of a fintwin session store
MIGRATIONS: tuple[str, ...] = (V1, V2, V3)
VERSION = len(MIGRATIONS)
