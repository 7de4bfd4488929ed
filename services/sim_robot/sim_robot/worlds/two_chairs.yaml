# Several alike (issue #16): the robot starts at the origin facing +x and sees two chairs of
# different colours, a red one on the left 3 m ahead and a green one on the right 4 m ahead, and a
# blue mailbox to the right of the green chair. A teal sofa stands behind the robot, out of view.
#
#   y = 4 ┌──────────────────────────────────┐
#         │            red chair (3, 1)      │
#   sofa  │  robot ▶                          │
#  (-2.5) │            green chair (4, -1)   │
#         │              blue mailbox (4.8, -2)
#   y = -4└──────────────────────────────────┘
#        x = -4                            x = 8
name: two_chairs
description: "Two alike chairs, red on the left and green on the right, a blue mailbox; a sofa behind."

floor:
  colour: [150, 150, 140]
  colour2: [128, 128, 120]
  tile: 1.0
background: [178, 204, 230]

walls:
  - {start: [-4.0, -4.0], end: [8.0, -4.0]}
  - {start: [8.0, -4.0], end: [8.0, 4.0]}
  - {start: [8.0, 4.0], end: [-4.0, 4.0]}
  - {start: [-4.0, 4.0], end: [-4.0, -4.0]}

objects:
  - label: chair
    description: "a red wooden chair with a backrest"
    pose: {x: 3.0, y: 1.0, yaw: 3.14159265}   # faces the robot (-x)
    colour: [185, 40, 35]
    parts: &chair
      - {shape: box, size: [0.44, 0.44, 0.05], z: 0.43}
      - {shape: box, size: [0.04, 0.04, 0.43], x: 0.19, y: 0.19}
      - {shape: box, size: [0.04, 0.04, 0.43], x: 0.19, y: -0.19}
      - {shape: box, size: [0.04, 0.04, 0.43], x: -0.19, y: 0.19}
      - {shape: box, size: [0.04, 0.04, 0.43], x: -0.19, y: -0.19}
      - {shape: box, size: [0.04, 0.44, 0.45], x: -0.2, z: 0.48}
  - label: chair
    description: "a green wooden chair with a backrest"
    pose: {x: 4.0, y: -1.0, yaw: 3.14159265}
    colour: [40, 150, 60]
    parts: *chair
  - label: mailbox
    description: "a blue mailbox on a grey post, for posting letters"
    pose: {x: 4.8, y: -2.0, yaw: 3.14159265}
    colour: [30, 70, 185]
    parts:
      - {shape: box, size: [0.1, 0.1, 0.7], colour: [90, 90, 95]}              # post
      - {shape: box, size: [0.45, 0.45, 0.4], z: 0.7}                          # box, top 1.1 m
  - label: sofa
    description: "a teal three-seater sofa"
    pose: {x: -2.5, y: 0.0, yaw: -1.5707963}  # behind the robot, facing +x
    colour: [55, 115, 125]
    parts:
      - {shape: box, size: [2.0, 0.85, 0.42]}                    # seat
      - {shape: box, size: [2.0, 0.2, 0.45], y: -0.325, z: 0.42}  # back
      - {shape: box, size: [0.2, 0.85, 0.2], x: 0.9, z: 0.42}     # armrests
      - {shape: box, size: [0.2, 0.85, 0.2], x: -0.9, z: 0.42}

robot:
  start: {x: 0.0, y: 0.0, yaw: 0.0}

camera:
  width: 640
  height: 480
  hfov: 1.085595        # TurtleBot3 Waffle's RGB camera
  mount: {x: 0.07, y: 0.0, z: 0.2}
  depth: {min: 0.1, max: 10.0}
