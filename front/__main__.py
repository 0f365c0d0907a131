from molc.cli import main

main()
