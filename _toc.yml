# Table of contents of the book (Jupyter Book 1.x, sphinx-external-toc format)
# Chapters of the first four parts are numbered (one sequence across the parts), and their
# figures, tables and equations per chapter ("Figure 6.2"); the back matter is not numbered.
# A new chapter is one more `- file:` line in its part.
format: jb-book
root: book/intro
parts:
  - caption: Foundations
    numbered: true
    chapters:
      - file: book/notation
      - file: notebooks/ch2_engine_torque
  - caption: The synthetic test cell
    numbered: true
    chapters:
      - file: notebooks/ch3_test_cell
      - file: book/data
      - file: book/recordings
      - file: book/engines
      - file: book/rerun_other_engine
  - caption: From crank-angle data to torque
    numbered: true
    chapters:
      - file: notebooks/ch4_torque_modelling
      - file: notebooks/ch5_torque_comparison
  - caption: The virtual pressure sensor
    numbered: true
    chapters:
      - file: notebooks/ch5_pressure_estimation
      - file: notebooks/ch6_beyond_the_thesis
      - file: notebooks/ch7_combustion
      - file: notebooks/ch8_cycle_by_cycle
  - caption: Back matter
    chapters:
      - file: notebooks/benchmarks
      - file: book/conclusions
      - file: book/api
      - file: book/references
