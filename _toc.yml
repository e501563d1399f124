# Table of contents of the book (Jupyter Book 1.x, sphinx-external-toc format)
# Chapters of the first four parts are numbered (one sequence across the parts) and their
# figures, tables and equations per chapter ("Figure 6.2"): a notebook chN_*.ipynb is the
# book's chapter N. The pages on the reader's own data and the back matter are not numbered.
# A new chapter is one more `- file:` line in its part (and, numbered, the next chN_ name).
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
  - caption: From crank-angle data to torque
    numbered: true
    chapters:
      - file: notebooks/ch4_torque_modelling
      - file: notebooks/ch5_torque_comparison
  - caption: The virtual pressure sensor
    numbered: true
    chapters:
      - file: notebooks/ch6_pressure_estimation
      - file: notebooks/ch7_beyond_the_thesis
      - file: notebooks/ch8_combustion
      - file: notebooks/ch9_cycle_by_cycle
  - caption: Your own data
    chapters:
      - file: book/data
      - file: book/recordings
      - file: book/engines
      - file: book/rerun_other_engine
  - caption: Back matter
    chapters:
      - file: notebooks/benchmarks
      - file: book/conclusions
      - file: book/api/index
        sections:
          - file: book/api/vsensor_core
          - file: book/api/vsensor_models
          - file: book/api/vsensor_analysis
          - file: book/api/vsensor_signals
          - file: book/api/vsensor_estimators
          - file: book/api/vsensor_calibration
          - file: book/api/vsensor_io
          - file: book/api/vsensor_pipeline
          - file: book/api/vsensor_evaluation
          - file: book/api/vsensor_plotting
      - file: book/references
