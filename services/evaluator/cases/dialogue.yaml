# Issue #16's conversations, in the two_chairs world (sim_robot/worlds/two_chairs.yaml): a red
# chair on the left at (3, 1), a green one on the right at (4, -1), a blue mailbox at (4.8, -2).
# Not one of the paper's experiments: `langnav eval --world two_chairs --cases <this file>`.
name: dialogue
robot: bot1
description: "Several alike answered, a stop and a change of mind mid-route (issue #16)"
cases:
  - id: chairs-answer-left
    prompt: "take me to the chair"
    start: {x: 0.0, y: 0.0}
    then:
      - {when: asking, say: "the left one"}     # the answer to "I see two chairs: …?"
    target: chair
    ground_truth: {x: 3.0, y: 1.0}
    target_radius_m: 0.22
    standoff_m: 0.3
  - id: mailbox-stop-mid-route
    prompt: "go to the mailbox"
    start: {x: 0.0, y: 0.0}
    then:
      - {when: navigating, after_m: 1.0, say: "stop"}
    expect: canceled
    target: mailbox
    ground_truth: {x: 4.8, y: -2.0}
    target_radius_m: 0.225
    standoff_m: 0.3
  - id: chair-then-mailbox-mid-route
    prompt: "go to the chair"
    start: {x: 0.0, y: 0.0}
    then:
      - {when: asking, say: "the right one"}
      - {when: navigating, after_m: 0.5, say: "take me to the mailbox instead"}
    target: mailbox
    ground_truth: {x: 4.8, y: -2.0}
    target_radius_m: 0.225
    standoff_m: 0.3
