# Every chapter listed here is built by the book and executed by tests/test_chapters.py.
format: jb-book
root: book/intro
parts:
  - caption: Appendix
    chapters:
      - file: book/appendix_errata
