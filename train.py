"""Train an image-only landing policy: `python train.py --task land_case1` (see mjland/agent/train.py)."""

from absl import app

from mjland.agent import train

if __name__ == "__main__":
    train.define_flags()
    app.run(train.main)
