"""Makes the sample camera frame the README's and docs' commands run on:
assets/sample/frame.png, 6 x 4 test-subset patches (64 px each) arranged as a 384 x 256 view
of the ground ahead (far rows at the top), with assets/sample/camera.yaml, the camera that
sees it (1.0 m up, pitched down 25 degrees). Seeded by the file list below, so rerunning it
gives the same bytes. Needs Pillow: `.venv/bin/python scripts/make_sample_frame.py`.
"""

from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
SUBSET = ROOT / "data" / "test_subset" / "img"
OUT = ROOT / "assets" / "sample"
PATCH = 64

# Rows from the top of the image (far, about 4.3-8 m ahead) to the bottom (near, ~1 m);
# columns from left (+y, the robot's left) to right. An asphalt lane on the left skirts a
# sand patch that lies across the straight line to a goal ahead.
LAYOUT = [
    ["asphalt", "asphalt", "grass", "grass", "grass", "slick_plate"],
    ["asphalt", "sand", "sand", "sand", "grass", "grass"],
    ["asphalt", "sand", "sand", "sand", "soil", "soil"],
    ["asphalt", "asphalt", "tile", "tile", "tile", "tile"],
]

CAMERA = """\
# The camera that sees assets/sample/frame.png (a ROS camera_info YAML with a pose;
# docs/camera.md): 384 x 256 px, f = 300 px, 1.0 m above the ground, pitched down 25 degrees.
image_width: 384
image_height: 256
camera_matrix: {rows: 3, cols: 3, data: [300, 0, 192, 0, 300, 128, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}
pose:
  translation: [0.0, 0.0, 1.0]
  rpy_deg: [0, 25, 0]
"""


def main():
    used = {}
    frame = Image.new("RGB", (PATCH * len(LAYOUT[0]), PATCH * len(LAYOUT)))
    for r, row in enumerate(LAYOUT):
        for c, cls in enumerate(row):
            files = sorted(SUBSET.glob(f"{cls}_*.png"))
            k = used.get(cls, 0)
            used[cls] = k + 1
            patch = Image.open(files[k % len(files)]).convert("RGB")
            assert patch.size == (PATCH, PATCH), (files[k], patch.size)
            frame.paste(patch, (c * PATCH, r * PATCH))
    OUT.mkdir(parents=True, exist_ok=True)
    frame.save(OUT / "frame.png", optimize=True)
    (OUT / "camera.yaml").write_text(CAMERA)
    print(f"wrote {OUT / 'frame.png'} ({frame.size[0]}x{frame.size[1]}) and {OUT / 'camera.yaml'}")


if __name__ == "__main__":
    main()
