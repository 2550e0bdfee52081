"""Key strings shared by writers and readers, so a renamed column breaks loudly in one place."""

FORMAT_VERSION = 1

# Folder layout of a dataset root (see docs/FORMAT.md).
META_DIR = "meta"
DATA_DIR = "data"
FRAMES_DIR = "frames"
GAZE_DIR = "gaze"
SYNC_DIR = "sync"
SALMAPS_DIR = "salmaps"
INFO_FILE = "info.json"
EPISODES_FILE = "episodes.parquet"

# Per-frame columns of data/ep_XXXXXX.parquet.
FRAME_INDEX = "frame_index"
TIMESTAMP = "timestamp"  # simulator clock, seconds since the episode started
ACTION_COLUMNS = ("steer", "gas", "brake")  # the oracle's clean labels
# A person's drive (drive --human) also records the oracle's action for the same state.
ORACLE_ACTION_COLUMNS = ("oracle_steer", "oracle_gas", "oracle_brake")
EXECUTED_COLUMNS = ("exec_steer", "exec_gas", "exec_brake")  # what the car received
SPEED = "speed"  # the car's measured speed, world units/s (a driver input with speed_input)
POSE_COLUMNS = ("x", "y", "heading", SPEED)
TARGET_COLUMNS = ("target_x", "target_y")  # the oracle's look-ahead point
REWARD = "reward"
ZOOM = "zoom"  # top-down camera zoom in force when the frame was rendered

# Per-episode metadata (episodes.parquet columns and the data file's schema metadata).
EPISODE_INDEX = "episode_index"
SPLIT_TRAIN = "train"
SPLIT_TEST = "test"
PARQUET_META_KEY = b"gazedrive"

# Arrays of one salmaps/<hash>/ep_XXXXXX.npz (docs/FORMAT.md), shared by writer and reader.
SALMAP_KEYS = (
    "maps",
    "gaze",
    "valid",
    "aug_frames",
    "aug_maps",
    "aug_gaze",
    "aug_source",
    "aug_corner",
)

# Cameras a dataset can be recorded through (meta/info.json "camera"; gazedrive.sim.cameras).
CAMERAS = ("top", "hood")
# Hood frame sides (px) a camera may render: below 16 the road is a few pixels, above 1024
# a frame costs more than the simulator step it shows.
MIN_FRAME_SIZE, MAX_FRAME_SIZE = 16, 1024
