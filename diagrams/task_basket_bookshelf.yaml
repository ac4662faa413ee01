# Thesis 6.1, "place-a-basket-on-bookshelf": grasp the bottle on top of the bookshelf, put it into the
# basket in front of the shelf, then raise the basket by its handles with both arms and place it on the
# bookshelf's top (bookshelf.sdf's frame top, at (0.70, 0, 0.10) m here). Baxter cannot reach the floor,
# nor a floor-standing bookshelf's top 1 m out (its wrists point down there only up to x = 0.8 m), so a
# low bookshelf (0.2 m) stands on the back of a table and the basket on the table in front of it.
# Both styluses rest: `drake-baxter task` hands them to the simulated operator (tasks/basket_plan.py).
# Sizes and places are assumptions (the thesis gives none): see models/scenes/. SI units.
name: task_basket_bookshelf
duration_s: 5.0
plant:
  time_step: 0.005   # as the other tasks (docs/tasks.md, Speed)
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: lagged
command_link: {delay_s: 0.01}    # the default scenario's network, each way
feedback_link: {delay_s: 0.01}
collision:
  estimator: scene_graph
arms:
  - side: right
  - side: left
scene:
  models:
    - {file: floor.sdf, name: floor, X_WM: {xyz: [0.0, 0.0, -0.93]}}   # under everything: what falls off lands
    - {file: table.sdf, name: table, X_WM: {xyz: [0.55, 0.0, -0.93]}}          # top at z = -0.10 m, x 0.25 to 0.85 m
    - {file: bookshelf.sdf, name: bookshelf, X_WM: {xyz: [0.55, 0.0, -0.10]}}   # on the table's back, top at 0.10 m
  objects:
    - {file: bottle_white.sdf, name: white_bottle, X_WO: {xyz: [0.70, -0.25, 0.20]}, target: true}  # on the top, right
    - {file: basket.sdf, name: basket, X_WO: {xyz: [0.40, 0.0, -0.10]}, target: true}      # on the table, 2.5 cm before the shelf
