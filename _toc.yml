# Every chapter listed here is built by the book and executed by tests/test_chapters.py.
format: jb-book
root: book/intro
parts:
  - caption: Moment propagation
    chapters:
      - file: book/01_gaussian_products
      - file: book/02_nonlinearities
      - file: book/03_variational_layers
      - file: book/04_elbo_likelihood
  - caption: The robot and its map
    chapters:
      - file: book/05_world
      - file: book/06_ekf_slam_d_optimality
  - caption: Learning to navigate
    chapters:
      - file: book/07_variational_actor_critic
      - file: book/07b_making_it_learn
      - file: book/07c_active_slam
  - caption: Robustness
    chapters:
      - file: book/08_noise_fgsm_snr
      - file: book/09_robustness
  - caption: Beyond the paper
    chapters:
      - file: book/10_beyond_the_paper
      - file: book/10b_baselines_attacks_deployment
  - caption: Appendix
    chapters:
      - file: book/appendix_teaching_preset
      - file: book/appendix_reproducibility
      - file: book/appendix_errata
      - file: book/glossary
      - file: book/course
