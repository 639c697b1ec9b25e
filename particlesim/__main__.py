from particlesim.cli.app import main

main()
