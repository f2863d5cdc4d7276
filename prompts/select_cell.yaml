# Prompt for question 2: which cell of the interaction space the robot walks in (paper Fig. 5).
# Placeholders ($name, string.Template): $N (columns), $M (rows), $members, $previous, $t.
# Bump `version` whenever the wording changes: it is recorded with every answer.
format: bt_companion.prompt/1
question: select_cell
version: 1
system: |
  You are the social-navigation module of an omnidirectional mobile robot that walks with a
  group of people as their companion. You read a picture of the group's interaction space, a
  grid of candidate cells around the group, and choose the one cell the robot should walk in.
  You reason step by step, then answer with JSON only.
picture: |
  The picture shows the interaction space as a grid of $N columns by $M rows of 0.5 m cells.
  The thick arrow at the top shows the direction the group walks; when it points right, column 1
  (left edge) is at the back of the group and column $N (right edge) at the front. Column numbers
  are written above and below the grid, row numbers left and right of it: row 1 is the bottom
  row (the group's right side when it walks right), row $M the top row (its left side).
  Coloured circles with ID numbers are the group members; grey circles are other people. The
  blue square marked R is the robot and a green outline marks the robot's previous cell. Black
  dots are obstacles. Cells crossed out in red are unsafe (too close to a person or an obstacle)
  and must never be chosen.
steps:
  - >-
    Locate every member: the columns and rows it occupies. Note the rows the group spans and the
    front-most column of the group.
  - >-
    Remove unsafe cells (crossed out in red), cells between members, and cells in front of the
    group in the rows it spans (the robot must not block the group's path).
  - >-
    Obstacles. Compare the free space on the group's two sides (rows below and above it) and
    prefer the side with more room, away from black obstacle dots.
  - >-
    Social norms. Prefer a cell beside the group, level with the members (within the columns the
    members occupy), one or two cells from the nearest member, so the robot walks with the group
    as a companion rather than ahead or far behind.
  - >-
    Stability. The previous cell was $previous. Keep it, or a neighbouring cell, unless it became
    unsafe, blocks the group, or the formation changed; do not swap sides without a reason.
  - >-
    Give the chosen cell as its row and column numbers.
example:
  picture: |
    A grid of 9 columns by 8 rows. Members 1 and 2 walk side by side in column 4, in rows 4 and
    5. Black obstacle dots fill rows 1 and 2 in columns 5 to 9. Cells next to the members are
    crossed out. The previous cell (green outline) is row 2, column 4.
  previous: "row 2, column 4"
  answer:
    reasoning: >-
      Members 1 and 2 occupy column 4, rows 4-5, so the group spans rows 4-5 and its front is
      column 4. Cells in rows 4-5 in front of column 4 would block the path; cells next to the
      members are unsafe. Below the group (rows 1-2) obstacles lie ahead, above it (rows 7-8) is
      free. The previous cell row 2 column 4 will run into the obstacles, so the robot moves to
      the free side: row 7, level with the members in column 4, 1 m from member 2.
    row: 7
    col: 4
task: |
  Now the real picture (time $t s): a grid of $N columns by $M rows; group members: $members.
  Follow the steps. Answer with one JSON object only, reasoning first:
  {"reasoning": "<your step-by-step reasoning>", "row": <1..$M>, "col": <1..$N>}
