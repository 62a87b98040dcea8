# Order of the book's pages. book/executed/* are written by `python -m is_core.book`.
format: jb-book
root: book/intro
parts:
  - caption: Methods
    numbered: true
    chapters:
      - file: book/system_model
      - file: book/intention_sharing
        sections:
          - file: book/executed/method
      - file: book/maddpg_training
      - file: book/baselines
      - file: book/environments
        sections:
          - file: book/executed/environments
  - caption: Experiments
    numbered: true
    chapters:
      - file: book/experiments/fig3
        sections:
          - file: book/executed/fig3
      - file: book/experiments/fig4
        sections:
          - file: book/executed/fig4
      - file: book/experiments/fig5
        sections:
          - file: book/executed/fig5
      - file: book/experiments/table1
        sections:
          - file: book/executed/table1
      - file: book/experiments/fig6
        sections:
          - file: book/executed/fig6
      - file: book/experiments/table2
        sections:
          - file: book/executed/table2
  - caption: Assessment
    numbered: true
    chapters:
      - file: book/authors_code
        sections:
          - file: book/executed/authors_parity
      - file: book/short_budget
        sections:
          - file: book/executed/short_budget
      - file: book/beyond_the_paper
        sections:
          - file: book/executed/message_ablation
          - file: book/executed/imagination
      - file: book/reproduction
        sections:
          - file: book/executed/reproduction
      - file: book/differences
      - file: book/performance
      - file: book/rerun
      - file: book/references
