from flamectl.cli.main import main

main()
