# Every chapter listed here is built by the book and executed by tests/test_chapters.py.
format: jb-book
root: book/intro
parts:
  - caption: The robot and its map
    chapters:
      - file: book/05_world
      - file: book/06_ekf_slam_d_optimality
  - caption: Appendix
    chapters:
      - file: book/appendix_errata
