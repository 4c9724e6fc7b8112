rold_add_test(server_test
  SOURCES service_test.cc latents_act_test.cc serve_process_test.cc security_test.cc
  LIBS rold_server rold_trainer rold_shards
  LABEL server)
