from quadsmc.cli import main

main()
