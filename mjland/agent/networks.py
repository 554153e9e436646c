"""Actor and critic networks (the paper's Figure 4) and the cheaper variants of the `fast` preset.

Images arrive as uint8 (B, H, W, 1) and are scaled to [0, 1] here, on the device.

Paper (Figure 4; filter counts and widths are not given, these are ours):
  encoder: 3 x [conv 5x5 stride 2 (pad 2) -> 2x2 max-pool -> ReLU], 32 filters each:
           128x128 -> 64 -> 32 -> 16 -> 8 -> 4 -> 2, i.e. 32 x 2 x 2 = 128 features;
  actor:   encoder -> FC 200 -> ReLU -> FC 200 -> ReLU -> FC 6 -> tanh, scaled to the action spec;
  critic:  encoder -> [features, action] -> FC 200 -> ReLU -> FC 200 -> ReLU -> FC 1.
The paper puts a ReLU on the Q output; we leave it linear because equation (1) has negative returns,
which a ReLU output could not represent.

An actor that reads the onboard sensors (`actor_sensors`) joins their readings, in units of
`sensors.TYPICAL_READING`, to the image features at its first fully connected layer, as the paper's
critic joins the action.
"""

import numpy as np
import torch
from torch import nn

from mjland.sim.sensors import TYPICAL_READING


class ConvEncoder(nn.Module):
    """3 x [conv 5x5 stride 2 -> max-pool 2x2 -> ReLU]; optional 2x2 average downsampling first.
    `frames` stacked greyscale images enter as that many input channels; with `normalise`, each is
    standardised over its pixels (zero mean, unit spread) after the downsampling."""

    def __init__(self, channels=(32, 32, 32), image_size=128, downsample=1, frames=1, normalise=False):
        super().__init__()
        self.normalise = normalise
        layers, in_channels = [], frames
        for out_channels in channels:
            layers += [nn.Conv2d(in_channels, out_channels, 5, stride=2, padding=2), nn.MaxPool2d(2), nn.ReLU()]
            in_channels = out_channels
        self.downsample = downsample
        self.net = nn.Sequential(*layers)
        with torch.no_grad():
            self.out_features = self.net(torch.zeros(1, frames, image_size // downsample,
                                                     image_size // downsample)).numel()

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = scaled_image(image, self.downsample)
        if self.normalise:   # a spread under one grey level is not amplified into noise
            mean, spread = x.mean((2, 3), keepdim=True), x.std((2, 3), keepdim=True)
            x = (x - mean) / spread.clamp_min(1.0 / 255.0)
        return self.net(x).flatten(1)


# Integer words as wide as a pixel's stacked frames divide: the bytes a gather moves as one element.
PIXEL_WORDS = ((4, torch.int32), (2, torch.int16), (1, torch.uint8))


def scaled_image(image: torch.Tensor, downsample: int) -> torch.Tensor:
    """(B, H, W, k) uint8 -> (B, k, H / d, W / d) float in [0, 1], each pixel the average of a d x d window.

    The floats and the memory format of `F.avg_pool2d(image.permute(0, 3, 1, 2).float() / 255, d)`, to
    the bit (tested), so policies trained with that fly the same; it took a fifth to a third of a `fast`
    update on a CPU. Here each window position is moved to a whole plane while the pixels are still
    bytes (a pixel's k frames moved as one integer word), and the planes are added in avg_pool2d's
    row-major order: contiguous additions, several times faster than avg_pool2d on the permuted view.

    Args:
      image: a uint8 batch of k stacked greyscale frames.
      downsample: the window's side d (1: no averaging); rows and columns past a multiple of d are dropped.
    """
    if downsample == 1:
        return image.permute(0, 3, 1, 2).float() / 255.0
    d = downsample
    batch, height, width, frames = image.shape
    height, width = height - height % d, width - width % d
    size, word = next((size, word) for size, word in PIXEL_WORDS if frames % size == 0)
    pixels = image[:, :height, :width].contiguous().view(word)
    planes = (pixels.reshape(batch, height // d, d, width // d, d, frames // size)
              .permute(2, 4, 0, 1, 3, 5).reshape(d * d, batch, height // d, width // d, frames // size)
              .view(torch.uint8).float().div_(255.0))     # the window's positions in row-major order
    total = planes[0].clone()
    for plane in planes[1:]:
        total.add_(plane)
    return total.div_(d * d).permute(0, 3, 1, 2)      # avg_pool2d's strides on the permuted view


def widen_frame_stack(first_conv_weight: torch.Tensor, frames: int) -> torch.Tensor:
    """The first convolution's weight for a longer frame stack, computing what it computed before.

    The new input channels, the older frames (stacks are oldest first), start at zero, so the widened
    encoder maps a stack to what the old one made of its newest frames; training then decides how
    much the differences between frames are worth.

    Args:
      first_conv_weight: (out channels, old frames, 5, 5), a ConvEncoder's `net.0.weight`.
      frames: the new frame-stack length, at least the old one.
    """
    out_channels, old_frames, *kernel = first_conv_weight.shape
    if frames < old_frames:
        raise ValueError(f"cannot narrow a frame stack from {old_frames} to {frames} images")
    widened = torch.zeros(out_channels, frames, *kernel, dtype=first_conv_weight.dtype)
    widened[:, frames - old_frames:] = first_conv_weight
    return widened


def widen_for_sensors(first_head_weight: torch.Tensor, sensor_features: int) -> torch.Tensor:
    """An image-only actor head's first weight with the sensor history's input columns added at zero
    (they follow the image features, as in `Actor.forward`), so the head computes what it did; training
    then decides what the readings are worth.

    Args:
      first_head_weight: (width, image features), an image-only `Actor`'s `head.0.weight`.
      sensor_features: the sensor history's width (`SensorScale.out_features`).
    """
    return torch.cat([first_head_weight, first_head_weight.new_zeros(len(first_head_weight), sensor_features)],
                     dim=1)


def mlp(in_features: int, hidden, out_features: int) -> nn.Sequential:
    layers = []
    for width in hidden:
        layers += [nn.Linear(in_features, width), nn.ReLU()]
        in_features = width
    layers.append(nn.Linear(in_features, out_features))
    return nn.Sequential(*layers)


class SensorScale(nn.Module):
    """Sensor histories (B, k * 7) divided by the typical size of each reading, so that they enter a
    network at about the size of the image features, and clipped to +-5 of those units: a touchdown's
    accelerometer spike (up to 16 g, only in an episode's last reading) stays bounded."""

    def __init__(self, readings: int):
        super().__init__()
        self.register_buffer("typical", torch.tensor(np.tile(TYPICAL_READING, readings), dtype=torch.float32))
        self.out_features = len(self.typical)

    def forward(self, sensors: torch.Tensor) -> torch.Tensor:
        return (sensors / self.typical).clamp(-5.0, 5.0)


class Actor(nn.Module):
    """Image (and, with `sensor_readings`, the sensor history) -> six commands: tanh output scaled to
    [minimum, maximum] of the action spec.

    Args:
      encoder: the image's `ConvEncoder`.
      hidden: the widths of the fully connected layers.
      minimum, maximum: the action spec's bounds.
      sensor_readings: the sensor readings the actor reads with each image stack (0: image only).
    """

    def __init__(self, encoder: ConvEncoder, hidden, minimum, maximum, sensor_readings: int = 0):
        super().__init__()
        self.encoder = encoder
        self.sensors = SensorScale(sensor_readings) if sensor_readings else None
        sensor_features = self.sensors.out_features if self.sensors else 0
        self.head = mlp(encoder.out_features + sensor_features, hidden, len(minimum))
        minimum = torch.tensor(np.array(minimum), dtype=torch.float32)
        maximum = torch.tensor(np.array(maximum), dtype=torch.float32)
        self.register_buffer("scale", (maximum - minimum) / 2)
        self.register_buffer("centre", (maximum + minimum) / 2)

    def forward(self, image: torch.Tensor, sensors: torch.Tensor = None) -> torch.Tensor:
        features = self.encoder(image)
        if self.sensors is not None:
            if sensors is None:
                raise ValueError("this actor reads the onboard sensors with the image; none were given")
            features = torch.cat([features, self.sensors(sensors)], dim=1)
        return self.centre + self.scale * torch.tanh(self.head(features))


class ImageCritic(nn.Module):
    """Q(image, action): the action (and the sensor history of an actor that reads one) joins the
    image features at the first fully connected layer."""

    def __init__(self, encoder: ConvEncoder, hidden, action_dim: int, sensor_readings: int = 0):
        super().__init__()
        self.encoder = encoder
        self.sensors = SensorScale(sensor_readings) if sensor_readings else None
        sensor_features = self.sensors.out_features if self.sensors else 0
        self.head = mlp(encoder.out_features + sensor_features + action_dim, hidden, 1)

    def forward(self, image: torch.Tensor, action: torch.Tensor, sensors: torch.Tensor = None):
        parts = [self.encoder(image)] + ([self.sensors(sensors)] if self.sensors is not None else []) + [action]
        return self.head(torch.cat(parts, dim=1)).squeeze(1)


class StateCritic(nn.Module):
    """Q(privileged state, action) for the asymmetric actor-critic: the deployed actor stays image-only."""

    def __init__(self, state_dim: int, hidden, action_dim: int):
        super().__init__()
        self.head = mlp(state_dim + action_dim, hidden, 1)

    def forward(self, state: torch.Tensor, action: torch.Tensor):
        return self.head(torch.cat([state, action], dim=1)).squeeze(1)
