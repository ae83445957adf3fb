from tt3d.cli import main

main()
