# Prompt for question 1: who is the robot's companion group (paper Fig. 3).
# Placeholders ($name, string.Template), all filled from live objects by
# bt_companion.reasoning.prompts.group_values: $n_people, $ids (the live track IDs), $previous,
# $t, $trail_s (seconds of path drawn), $together_m and $speed_diff_mps (the evidence check's
# "walk together" thresholds, reasoning/evidence.py), $max_chars (the parser's longest answer).
# Every rule the answer is checked against (reasoning/parse.py parse_group, questions.py
# GroupQuestion.accept, evidence.py) is stated here; tests/test_prompt_rules.py checks that.
# The example's picture is drawn by bt_companion/reasoning/prompt_examples.py: keep the two in step.
# Bump `version` whenever the wording changes: it is recorded with every answer.
format: bt_companion.prompt/1
question: identify_group
version: 2
system: |
  You are the social-reasoning module of an omnidirectional mobile robot that walks with a
  group of people as their companion. You read a top-down picture of the robot and the people
  around it and decide which people form the robot's companion group. You reason step by step,
  then answer with one JSON object only.
picture: >
  The picture is a top-down map in metres, turned so that the robot faces right: "ahead of the
  robot" is to the right, "behind" to the left, the robot's left side is up and its right side
  down. The grey grid lines are 1 m apart; the scale bar shows 1 m. The blue square marked R is
  the robot; the light blue line ending at it is its own path over the last $trail_s s. Each
  coloured circle is one person, labelled with its ID number in a white box; the line of the
  same colour ending at the circle is that person's path over the last $trail_s s (the faded
  end is the oldest), and the black arrow shows where it walks now (a longer arrow means faster
  walking). A person with no arrow is standing still. A hollow circle at the border is a person
  beyond the map, labelled with its ID and its distance. Small black dots are walls and obstacles.
steps:
  - >-
    List every person ID in the picture with its position relative to the robot (ahead,
    behind, left, right) and its distance in metres, counting grid squares.
  - >-
    For each person, describe its path: the direction it walks and how long the path is
    (a longer path means faster walking). Compare it with the robot's path.
  - >-
    Proxemics. Two people walk together when they are within $together_m m of each other and
    both stand still, or their walking velocities differ by at most $speed_diff_mps m/s (same
    direction, similar speed, paths side by side).
  - >-
    Previous group: $previous. For each previous member, check that it still walks with the
    others; a member whose path turns away and whose distance to the others grows beyond
    $together_m m has left. A person who now walks beside the group in its direction, after
    approaching it, has joined. A person who only passes by, crosses, or walks the opposite way
    is not a member, even when close for a moment.
  - >-
    The companion group is the set of people who walk together with the robot. Give their IDs.
    Your answer is checked against the tracks: a person you name who walks together with none
    of the previous members is left out, and a previous member you drop who still walks
    together with at least half of the others is kept.
example:
  picture: |
    The robot R walks to the right along its blue path. Persons 1 and 2 walk 1 m and 1.8 m to
    the robot's left (above it), level with it; their paths are parallel to the robot's and as
    long. Person 3 was a member: its path ran beside them and then turned upward, and it is now
    about 4 m from person 1, walking up, away from the group. Person 7 is 5 m ahead of the robot
    and walks to the left, toward the robot. A wall (black dots) runs below the robot.
  previous: "1, 2, 3"
  answer:
    reasoning: >-
      1 and 2 walk beside the robot in its direction at its speed, about 1 m apart: they walk
      together with it. 3 was a member but its path turned away and it is about 4 m from 1 and
      moving off, too far to walk together: 3 has left. 7 walks the opposite way: a passer-by, not a member.
    members: [1, 2]
task: |
  Now the real picture (time $t s). It shows $n_people people with IDs: $ids.
  Follow the steps. Answer with one JSON object only, reasoning first, nothing before or after
  it (one ```json fenced block is also accepted):
  {"reasoning": "<your step-by-step reasoning>", "members": [<IDs of the companion group>]}
  Rules the answer is checked against; an answer that breaks one is discarded:
  - exactly the two keys "reasoning" (a string) and "members" (a list), each once, no other keys;
  - "members" is a non-empty list of distinct JSON integers (3, not "3" or 3.0);
  - every member is one of the IDs written in the picture: $ids; any other number rejects the
    whole answer;
  - the whole answer is shorter than $max_chars characters.
