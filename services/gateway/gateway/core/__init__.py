"""The gateway's pure logic; nothing here touches HTTP or the bus.

``gateway.app`` and ``gateway.adapters`` translate between the wire and these rooms:
``errors`` (``ApiError``, statuses), ``inputs`` (bodies, submissions), ``access`` (keys,
origins, rate limits), ``health`` (``assess_health``), ``frames`` (the websocket's frames, in
``seq`` order).
"""
