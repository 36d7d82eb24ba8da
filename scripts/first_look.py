"""Makes docs/img/first_look.png, README's picture: the sample frame, what `rsnet navigate`
makes of it (classes with the planned path drawn back into the camera) and its plan over the
ground cost grid, side by side. Run after README's navigate command (it reads out/nav/):
`.venv/bin/python scripts/first_look.py`. Needs Pillow.
"""

from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
HEIGHT = 300


def scaled(path):
    im = Image.open(path).convert("RGB")
    return im.resize((round(im.width * HEIGHT / im.height), HEIGHT), Image.LANCZOS)


def main():
    panels = [
        scaled(ROOT / "assets" / "sample" / "frame.png"),
        scaled(ROOT / "out" / "nav" / "overlay.png"),
        scaled(ROOT / "out" / "nav" / "plan.png"),
    ]
    gap = 8
    out = Image.new("RGB", (sum(p.width for p in panels) + gap * (len(panels) - 1), HEIGHT), "white")
    x = 0
    for p in panels:
        out.paste(p, (x, 0))
        x += p.width + gap
    dest = ROOT / "docs" / "img" / "first_look.png"
    out.save(dest, optimize=True)
    print(f"wrote {dest} ({out.width}x{out.height})")


if __name__ == "__main__":
    main()
