from idmbench.cli.main import main

main()
