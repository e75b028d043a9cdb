"""probescan's files, one module per format: rigs (``rig``: probescan's JSON;
``opencv_yaml``: OpenCV FileStorage import), pattern sequences (``sequence``), point clouds
(``ply``), nominal meshes (``mesh``: STL, PLY, OBJ; ``step``: STEP tessellated), flag
models (``flag``) and their printable artwork (``flag_pdf``), tip calibrations (``probe``),
probed points (``points_csv``) and report pages (``report``).

``files`` holds what every format shares: reads and atomic writes whose errors name the
file (:class:`~probescan.errors.InputError`). The formats are described in
docs/formats.md. The names below are imported on first use.
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "files": [
            "check_output_file", "check_output_folder", "parse_json", "parsing", "read_bytes",
            "read_text", "write_atomic", "write_text_atomic",
        ],
        "flag": ["check_flag_sizes", "load_flag_model", "save_flag_model"],
        "flag_pdf": ["ArtworkPage", "artwork_page", "artwork_pdf", "write_artwork_pdf"],
        "mesh": ["read_mesh"],
        "opencv_yaml": [
            "KEY_SETS", "ImportedRig", "KeySet", "import_opencv", "match_key_set",
            "parse_opencv_yaml", "rig_from_opencv",
        ],
        "ply": ["PlyCloud", "read_ply", "write_ply"],
        "points_csv": ["probe_points_csv", "read_probe_points", "write_probe_points"],
        "probe": [
            "probe_calibration_from_dict", "probe_calibration_to_dict", "read_probe_calibration",
            "write_probe_calibration",
        ],
        "report": ["write_report"],
        "rig": [
            "MIN_BASELINE_MM", "RigFile", "camera_from_dict", "camera_to_dict", "check_baseline",
            "load_rig", "read_rig", "rig_from_dict", "rig_metadata", "rig_to_dict", "save_rig",
        ],
        "sequence": ["read_sequence", "write_sequence"],
        "step": ["CHORD_TOL_MM", "read_step"],
    },
)  # fmt: skip
