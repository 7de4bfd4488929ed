"""Simulated VLM server: OpenAI-compatible and Ollama chat APIs answered from ground truth.

The vlm proxy sends the robot's RGB frame (a JPEG/PNG image) and ``Request: <user text>``.
This server finds the simulated frame the image came from (``FrameHistory.match``), chooses the
target class among the objects visible in it with a real sentence embedder (all-MiniLM-L6-v2,
``sim_robot.core.embedder``), and answers the way the configured model family does: a JSON object,
by default inside a ```json fence, with every visible instance of the target under the family's
key (``bbox_2d``; ``box_2d`` for Gemini) in its box convention (``settings.convention``, see
``shared.boxes``). Like a real model it can be wrong on purpose (``box_jitter_px``,
``miss_rate``, seeded by ``seed``). See ``VLM_SERVER.md`` beside the package.

Rooms:
  * ``settings``: ``VlmServerSettings`` and the model each convention is served as;
  * ``wire``: the OpenAI and Ollama request bodies, their images and texts;
  * ``choice``: the target class a request means (``TargetChooser``);
  * ``tasks``: locate, describe or choose, read from the instructions; what is seen;
  * ``pick``: the instance the words pick by what the image shows;
  * ``replies``: the reply sentences;
  * ``noise``: the seeded misses and box jitter;
  * ``answers``: the answer JSON, boxes in the configured convention;
  * ``api``: ``create_app``, the routes.
"""

from sim_robot.vlm_server.api import create_app
from sim_robot.vlm_server.choice import DEFAULT_DESCRIPTIONS, Choice, TargetChooser
from sim_robot.vlm_server.replies import compose_reply
from sim_robot.vlm_server.settings import DEFAULT_MODELS, VlmServerSettings

__all__ = [
    "DEFAULT_DESCRIPTIONS",
    "DEFAULT_MODELS",
    "Choice",
    "TargetChooser",
    "VlmServerSettings",
    "compose_reply",
    "create_app",
]
