# Table of contents of the book (Jupyter Book 1.x, sphinx-external-toc format)
format: jb-book
root: book/intro
parts:
  - caption: Foundations
    chapters:
      - file: book/notation
      - file: notebooks/ch2_engine_torque
  - caption: The synthetic test cell
    chapters:
      - file: notebooks/ch3_test_cell
      - file: book/data
      - file: book/recordings
      - file: book/rerun_other_engine
  - caption: From crank-angle data to torque
    chapters:
      - file: notebooks/ch4_torque_modelling
      - file: notebooks/ch5_torque_comparison
  - caption: The virtual pressure sensor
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
