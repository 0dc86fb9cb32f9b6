from alfredmat.cli import main

main()
