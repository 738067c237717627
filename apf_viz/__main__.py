from apf_viz.cli import main

main()
